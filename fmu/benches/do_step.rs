//! What the FMU adds to the core step: `fmi2DoStep` / `fmi3DoStep` called through the Rust ABI
//! in this process against `linkavoid::step` on the same inputs, in the same run.
//!
//! ```text
//! cargo bench -p linkavoid-fmu --bench do_step -- --warm-up-time 1 --measurement-time 3
//! ```

use std::ffi::{c_void, CString};
use std::hint::black_box;
use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use linkavoid::{Params, RobotModel, StepData, StepInput, Task, UrdfOptions};
use linkavoid_fmu::fmi2::*;
use linkavoid_fmu::fmi3::*;
use linkavoid_fmu::instance::{sphere_obstacle, Status};
use linkavoid_fmu::model_description::{token, FmiVersion};
use linkavoid_fmu::variables::{table, Var};
use nalgebra::Vector3;

const Q: [f64; 7] = [0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0];
const XDOT: [f64; 3] = [0.05, 0.0, -0.02];
/// Beside the forearm and the wrist of the iiwa at `Q`: both links avoid.
const SPHERES: [([f64; 3], f64, [f64; 3]); 2] = [
    ([0.35, 0.18, 0.75], 0.06, [0.0, -0.1, 0.0]),
    ([0.55, -0.15, 0.45], 0.05, [0.0, 0.0, 0.0]),
];

fn urdf_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../urdf")
}

fn fmi2_instance() -> *mut c_void {
    let name = CString::new("bench").unwrap();
    let guid = CString::new(token(FmiVersion::V2)).unwrap();
    let uri = CString::new(format!("file://{}", urdf_dir().display())).unwrap();
    let callbacks = CallbackFunctions {
        logger: None,
        allocate_memory: None,
        free_memory: None,
        step_finished: None,
        component_environment: std::ptr::null_mut(),
    };
    // SAFETY: valid strings and callbacks for the calls; the instance is freed by the caller.
    unsafe {
        let c = fmi2Instantiate(
            name.as_ptr(),
            1,
            guid.as_ptr(),
            uri.as_ptr(),
            &callbacks,
            0,
            0,
        );
        assert!(!c.is_null());
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), Status::Ok);
        assert_eq!(fmi2EnterInitializationMode(c), Status::Ok);
        let t = table();
        let set = |var: Var, first: usize, values: &[f64]| {
            let v = t.get(var);
            let vrs: Vec<u32> = (0..values.len())
                .map(|k| (v.offset + first + k) as u32)
                .collect();
            assert_eq!(
                fmi2SetReal(c, vrs.as_ptr(), vrs.len(), values.as_ptr()),
                Status::Ok
            );
        };
        set(Var::Q, 0, &Q);
        set(Var::EndEffectorVelocity, 0, &XDOT);
        let n = SPHERES.len() as i32;
        let n_vr = t.get(Var::NObstacles).offset as u32;
        assert_eq!(fmi2SetInteger(c, &n_vr, 1, &n), Status::Ok);
        for (k, (center, r, v)) in SPHERES.iter().enumerate() {
            set(Var::ObstacleCenter, 3 * k, center);
            set(Var::ObstacleRadius, k, &[*r]);
            set(Var::ObstacleVelocity, 3 * k, v);
        }
        assert_eq!(fmi2ExitInitializationMode(c), Status::Ok);
        c
    }
}

fn fmi3_instance() -> *mut c_void {
    let name = CString::new("bench").unwrap();
    let tok = CString::new(token(FmiVersion::V3)).unwrap();
    let path = CString::new(format!("{}/", urdf_dir().display())).unwrap();
    let t = table();
    // SAFETY: valid strings for the calls; the instance is freed by the caller.
    unsafe {
        let c = fmi3InstantiateCoSimulation(
            name.as_ptr(),
            tok.as_ptr(),
            path.as_ptr(),
            false,
            false,
            false,
            false,
            std::ptr::null(),
            0,
            std::ptr::null_mut(),
            None,
            std::ptr::null(),
        );
        assert!(!c.is_null());
        assert_eq!(
            fmi3EnterInitializationMode(c, false, 0.0, 0.0, false, 0.0),
            Status::Ok
        );
        let mut centers = [0.0; 48];
        let mut radii = [0.05; 16];
        let mut vel = [0.0; 48];
        for (k, (center, r, v)) in SPHERES.iter().enumerate() {
            centers[3 * k..3 * k + 3].copy_from_slice(center);
            radii[k] = *r;
            vel[3 * k..3 * k + 3].copy_from_slice(v);
        }
        for (var, values) in [
            (Var::Q, &Q[..]),
            (Var::EndEffectorVelocity, &XDOT[..]),
            (Var::ObstacleCenter, &centers[..]),
            (Var::ObstacleRadius, &radii[..]),
            (Var::ObstacleVelocity, &vel[..]),
        ] {
            let vr = t.get(var).fmi3_vr();
            assert_eq!(
                fmi3SetFloat64(c, &vr, 1, values.as_ptr(), values.len()),
                Status::Ok
            );
        }
        let n = SPHERES.len() as i32;
        assert_eq!(
            fmi3SetInt32(c, &t.get(Var::NObstacles).fmi3_vr(), 1, &n, 1),
            Status::Ok
        );
        assert_eq!(fmi3ExitInitializationMode(c), Status::Ok);
        c
    }
}

fn bench(c: &mut Criterion) {
    let model = RobotModel::from_urdf_file(urdf_dir().join("iiwa14.urdf"), &UrdfOptions::default())
        .unwrap();
    let mut data = StepData::new(&model);
    let obstacles: Vec<_> = SPHERES
        .iter()
        .map(|(c, r, v)| sphere_obstacle(*c, *r, *v))
        .collect();
    let params = Params::default();
    let input = StepInput {
        q: &Q,
        obstacles: &obstacles,
        task: Task::Velocity(Vector3::from(XDOT)),
        params: &params,
        base_pose: None,
        joint_velocity_limits: &[],
    };
    let out = linkavoid::step(&model, &mut data, &input).unwrap();
    assert!(
        !out.active_points.is_empty(),
        "the bench must exercise the avoidance"
    );

    let mut g = c.benchmark_group("step_vs_do_step");
    g.bench_function("core linkavoid::step", |b| {
        b.iter(|| linkavoid::step(&model, &mut data, black_box(&input)).unwrap())
    });

    let c2 = fmi2_instance();
    let qdot_vrs: Vec<u32> = (0..7)
        .map(|k| (table().get(Var::Qdot).offset + k) as u32)
        .collect();
    let q_vrs: Vec<u32> = (0..7)
        .map(|k| (table().get(Var::Q).offset + k) as u32)
        .collect();
    let mut t = 0.0;
    g.bench_function("fmi2DoStep", |b| {
        b.iter(|| {
            // SAFETY: live instance.
            let st = unsafe { fmi2DoStep(c2, black_box(t), 1e-3, 1) };
            t += 1e-3;
            st
        })
    });
    let mut qdot = [0.0; 7];
    g.bench_function("fmi2SetReal q + fmi2DoStep + fmi2GetReal qdot", |b| {
        b.iter(|| {
            // SAFETY: live instance; the arrays hold seven elements.
            unsafe {
                fmi2SetReal(c2, q_vrs.as_ptr(), 7, black_box(Q.as_ptr()));
                fmi2DoStep(c2, t, 1e-3, 1);
                fmi2GetReal(c2, qdot_vrs.as_ptr(), 7, qdot.as_mut_ptr());
            }
            t += 1e-3;
            qdot[0]
        })
    });

    let c3 = fmi3_instance();
    let (mut e, mut term, mut early, mut last) = (false, false, false, 0.0);
    g.bench_function("fmi3DoStep", |b| {
        b.iter(|| {
            // SAFETY: live instance; valid out-pointers.
            let st = unsafe {
                fmi3DoStep(
                    c3,
                    black_box(t),
                    1e-3,
                    true,
                    &mut e,
                    &mut term,
                    &mut early,
                    &mut last,
                )
            };
            t += 1e-3;
            st
        })
    });
    g.finish();
    // SAFETY: live instances, not used afterwards.
    unsafe {
        fmi2FreeInstance(c2);
        fmi3FreeInstance(c3);
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
