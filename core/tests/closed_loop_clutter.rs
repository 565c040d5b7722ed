//! No link enters an obstacle in closed loop: the clutter benchmark's 300 problems (shelves, a
//! tunnel, boxes on a table; goals a few cm from a box) replayed for the iiwa14 and for two
//! arms we did not build for, PyBullet's panda with its hand and fingers and its xarm6, both
//! loaded as shipped.
//!
//! The problems come from `tools/export_clutter_scenes.py` (`tests/reference/clutter_scenes.json`),
//! the same draws as `linkavoid experiment clutter`. Each run integrates the step's command at
//! the benchmark's 10 ms with its velocity task (`K (g - x_e)`, at most `v_e`, each robot's
//! defaults), with the model's own distance (every shape of every link that can move) as the
//! truth; the Python benchmark keeps PyBullet's meshes as its truth. A link may only end inside
//! a box after a step that said so (`Infeasible`: the limits forbade the escape).

#[path = "common/clutter_scenes.rs"]
mod clutter_scenes;

use linkavoid::{
    link_obstacle_proximity, step, Obstacle, Params, RobotModel, StepData, StepInput, StepStatus,
    Task,
};

const DT: f64 = 0.01;
const DURATION: f64 = 6.0;
const TOLERANCE: f64 = 0.01;

/// The smallest distance between a link that can move and a box (the influence distance when
/// none is nearer).
fn clearance(model: &RobotModel, data: &mut StepData, q: &[f64], obstacles: &[Obstacle]) -> f64 {
    model.forward_kinematics(q, &mut data.kinematics).unwrap();
    let mut found = Vec::new();
    link_obstacle_proximity(model, &data.kinematics, obstacles, 0.2, &mut found);
    found
        .iter()
        .filter(|p| p.link >= 1)
        .map(|p| p.distance)
        .fold(0.2, f64::min)
}

/// What one closed-loop run did.
struct Run {
    reached: bool,
    infeasible: bool,
    /// The smallest clearance of the run.
    worst: f64,
}

/// Replays `problem` with `params`, asserting that no link is inside a box unless an
/// `Infeasible` step came before.
fn replay(
    name: &str,
    model: &RobotModel,
    data: &mut StepData,
    problem: &clutter_scenes::Problem,
    params: &Params,
) -> Run {
    let (mut q, goal, obstacles) = (problem.start_q.clone(), problem.goal, &problem.boxes);
    let seed = problem.seed;
    let mut run = Run {
        reached: false,
        infeasible: false,
        worst: f64::INFINITY,
    };
    for k in 0..=(DURATION / DT).round() as usize {
        let distance = clearance(model, data, &q, obstacles);
        run.worst = run.worst.min(distance);
        assert!(
            distance > 0.0 || run.infeasible,
            "{name} seed {seed} step {k} (p_c {} m): a link {:.2} mm inside a box with no \
             Infeasible step before",
            params.critical_distance,
            -distance * 1e3
        );
        let error = goal - data.kinematics.end_effector_position();
        if error.norm() < TOLERANCE {
            run.reached = true;
            break;
        }
        let force = error * params.attractive_gain;
        let velocity = force * 1f64.min(params.max_end_effector_speed / force.norm());
        let out = step(
            model,
            data,
            &StepInput {
                q: &q,
                obstacles,
                task: Task::Velocity(velocity),
                params,
                base_pose: None,
                joint_velocity_limits: &[],
            },
        )
        .unwrap();
        run.infeasible |= out.status == StepStatus::Infeasible;
        for (qj, v) in q.iter_mut().zip(&out.qdot) {
            *qj += v * DT;
        }
    }
    run
}

/// Replays the problems of `seeds` (each must be among `problems`) with `params`, as `replay`.
fn replay_seeds(
    name: &str,
    model: &RobotModel,
    data: &mut StepData,
    problems: &[clutter_scenes::Problem],
    seeds: &[u64],
    params: &Params,
) {
    params.validate().unwrap();
    let chosen: Vec<_> = problems
        .iter()
        .filter(|p| seeds.contains(&p.seed))
        .collect();
    assert_eq!(
        chosen.len(),
        seeds.len(),
        "the seeds are among the problems"
    );
    for problem in chosen {
        replay(name, model, data, problem, params);
    }
}

#[test]
fn no_link_enters_a_box_on_the_clutter_benchmark_problems() {
    for (name, model, problems) in clutter_scenes::robots() {
        let params = Params::for_robot(&model);
        let mut data = StepData::new(&model);
        let (mut runs, mut infeasible_runs, mut reached) = (0, 0, 0);
        let mut worst = f64::INFINITY;
        for problem in &problems {
            let run = replay(&name, &model, &mut data, problem, &params);
            runs += 1;
            reached += usize::from(run.reached);
            infeasible_runs += usize::from(run.infeasible);
            worst = worst.min(run.worst);
        }
        println!(
            "{name}: {runs} problems, reached {reached}, with an Infeasible step {infeasible_runs}, \
             smallest distance {:.2} mm",
            worst * 1e3
        );
        assert!(runs >= 100, "{name}: {runs} problems");
        // Goals reached with each robot's defaults (docs/step.md, section 0: 80 / 91 / 94;
        // 80 / 89 / 89 with the iiwa14's for all three), less a margin for rounding that tips
        // a run near its tolerance either way; with the full `s` of section 6 they were
        // 69 / 80 / 80.
        let floor = match name.as_str() {
            "iiwa14" => 78,
            "panda" => 89,
            _ => 92,
        };
        assert!(
            reached >= floor,
            "{name}: {reached} goals reached, expected {floor} or more"
        );
    }
}

/// A small critical distance must not shrink the corner band below a corner's travel per step
/// (`docs/step.md`, section 8): with the band at `2 p_c` alone the panda's hand entered a box
/// while its wrist turned at joint 7's limit, in these problems (36 of 100 with `p_c` = 1 mm,
/// seed 83 with 7.5 mm).
#[test]
fn a_small_critical_distance_keeps_the_panda_out_of_the_boxes() {
    let failed_at_1_mm = [0, 1, 2, 6, 7, 9, 11, 21, 22, 42, 45, 55, 60, 83, 89, 96];
    for (name, model, problems) in clutter_scenes::robots() {
        if name != "panda" {
            continue;
        }
        let mut data = StepData::new(&model);
        for (critical_distance, seeds) in [(0.001, &failed_at_1_mm[..]), (0.0075, &[83][..])] {
            let params = Params {
                critical_distance,
                ..Params::default()
            };
            replay_seeds(&name, &model, &mut data, &problems, seeds, &params);
        }
    }
}

/// Each robot gets its own defaults by the name its description gives itself, wherever it was
/// loaded from (`docs/step.md`, section 0); a copy under another name gets the common ones.
#[test]
fn each_robot_gets_its_defaults_by_its_description_name() {
    for (name, mut model, _) in clutter_scenes::robots() {
        let common = Params::default();
        let expected = match name.as_str() {
            "panda" => Params {
                singular_value_threshold: 0.1,
                damper_gain: 4.0,
                ..common
            },
            "xarm6" => Params {
                critical_distance: 0.015,
                ..common
            },
            _ => common,
        };
        assert_eq!(Params::for_robot(&model), expected, "{name}");
        expected.validate().unwrap();
        model.name = format!("{name} copy");
        assert_eq!(Params::for_robot(&model), common, "{name} renamed");
    }
}

/// With the layer on, no link enters a box at a critical distance of 0 (the layer does all the
/// avoiding) or 5 mm, with the panda's damper gain or half of it (`docs/step.md`, section 8,
/// the edge rows). Without the edge rows a link ended 0.01-0.5 mm inside a box with every
/// step's dampers held: in seed 5 (`p_c` 0, `xi` 2) the panda's last link (hand and fingers
/// merged, four hulls) lay against box 3 along one hull's face, the two ends of that contact
/// about 78 mm apart either side of the wrist's axis and no hull vertex within 10 mm of the
/// box. The wrist swung between +2.61 and -2.61 rad/s (its limit) from step to step; each step
/// the pair's witness was one end, whose damper held, while the turn brought the other end,
/// which had no row, in by 1-2.6 mm (at step 143 from 2.06 mm, inside the stopping distance,
/// to 0.50 mm inside the box).
#[test]
fn no_link_enters_a_box_with_a_small_critical_distance() {
    let cases: [(f64, f64, &[u64]); 3] = [
        (0.0, 2.0, &[5, 54]),
        (0.0, 4.0, &[5, 36, 54, 66]),
        (0.005, 4.0, &[24]),
    ];
    for (name, model, problems) in clutter_scenes::robots() {
        if name != "panda" {
            continue;
        }
        let mut data = StepData::new(&model);
        for (critical_distance, damper_gain, seeds) in cases {
            let params = Params {
                critical_distance,
                damper_gain,
                ..Params::for_robot(&model)
            };
            replay_seeds(&name, &model, &mut data, &problems, seeds, &params);
        }
    }
}
