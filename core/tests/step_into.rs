//! `step_into` (a step written into a kept `StepOutput`) answers what `step` answers, bit for
//! bit, whatever the kept output held before: seeded scenes of 0 to 12 obstacles around the
//! arm, in the root frame and under a base pose, with and without the safety layer, one kept
//! output (and one kept scratch) carried through all of them, so that its vectors shrink and
//! grow from one step to the next.

mod common;
#[path = "common/step_scenes.rs"]
mod step_scenes;
mod step_support;

use linkavoid::{step, step_into, Params, StepData, StepInput, StepOutput, Task};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use common::Rng;

/// `Debug` writes every number so that it reads back exactly (and -0.0 apart from 0.0): equal
/// texts are equal bits.
fn bits(out: &StepOutput) -> String {
    format!("{out:?}")
}

#[test]
fn step_into_a_kept_output_is_step_bit_for_bit() {
    let model = step_support::iiwa();
    let mut rng = Rng::new(0x57E9_1A70);
    let mut kept_data = StepData::new(&model);
    let mut kept = StepOutput::default();
    let (mut with_points, mut fewer_points_than_before, mut under_a_base) = (0, 0, 0);
    for case in 0..300 {
        let q = rng.configuration(&model);
        let count = (rng.next_u64() % 13) as usize;
        let obstacles: Vec<_> = (0..count)
            .map(|_| {
                let kind = (rng.next_u64() % 4) as u8;
                let size = [
                    rng.uniform(0.02, 0.1),
                    rng.uniform(0.02, 0.2),
                    rng.uniform(0.02, 0.1),
                ];
                step_scenes::obstacle(
                    step_scenes::obstacle_shape(kind, size),
                    Point3::new(
                        rng.uniform(-0.7, 0.7),
                        rng.uniform(-0.7, 0.7),
                        rng.uniform(0.0, 1.3),
                    ),
                    Vector3::new(rng.uniform(-3.0, 3.0), 0.0, rng.uniform(-3.0, 3.0)),
                    Vector3::new(rng.uniform(-0.2, 0.2), 0.0, 0.0),
                )
            })
            .collect();
        let params = Params {
            safety_layer: case % 3 != 0,
            ..Params::default()
        };
        let base = Isometry3::from_parts(
            Translation3::new(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), 0.2),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, rng.uniform(-3.0, 3.0))),
        );
        let input = StepInput {
            base_pose: (case % 2 == 1).then_some(base),
            ..step_scenes::request(
                &q,
                &obstacles,
                Task::Velocity(Vector3::new(0.05, -0.02, 0.03)),
                &params,
            )
        };
        let reference = step(&model, &mut StepData::new(&model), &input).expect("a valid step");
        let points_before = kept.active_points.len();
        step_into(&model, &mut kept_data, &input, &mut kept).expect("a valid step");
        assert_eq!(bits(&kept), bits(&reference), "case {case}");
        with_points += usize::from(!reference.active_points.is_empty());
        fewer_points_than_before += usize::from(reference.active_points.len() < points_before);
        under_a_base += usize::from(input.base_pose.is_some());
    }
    // The cases exercised what they are for.
    assert!(with_points >= 60, "{with_points} cases with active points");
    assert!(
        fewer_points_than_before >= 30,
        "{fewer_points_than_before} cases with fewer points than the kept output held"
    );
    assert!(
        under_a_base >= 100,
        "{under_a_base} cases under a base pose"
    );

    // A refused input leaves the kept output as it was.
    let before = bits(&kept);
    let q = vec![f64::NAN; model.dof()];
    let params = Params::default();
    let input = step_scenes::request(&q, &[], Task::Velocity(Vector3::zeros()), &params);
    let refused = step_into(&model, &mut kept_data, &input, &mut kept);
    assert!(refused.is_err());
    assert_eq!(bits(&kept), before);
}
