//! Forward kinematics and geometric Jacobians: against an independent matrix implementation
//! of the fixture chain, against central finite differences of the forward kinematics, against
//! PyBullet's reference data (`tests/reference/kinematics_*.json`, made by
//! `tools/make_reference.py`: link frames and the 6 x n Jacobian of `calculateJacobian` for the
//! iiwa14, PyBullet's kuka_iiwa, the panda and the xarm6), and across threads sharing one model.

mod common;

use common::{fixture_chain, iiwa14, pybullet_data, reference, reference_urdf, Rng};
use linkavoid::{JointKind, KinematicsData, RobotModel, UrdfOptions};
use nalgebra::{
    Isometry3, Matrix3, Matrix3xX, Matrix4, Matrix6xX, Point3, Quaternion, UnitQuaternion, Vector3,
};

/// Rotation from URDF roll, pitch, yaw written out: `Rz(yaw) Ry(pitch) Rx(roll)`.
fn rpy_matrix(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rz = Matrix3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0);
    rz * ry * rx
}

/// Homogeneous transform from a URDF origin.
fn origin(xyz: [f64; 3], rpy: [f64; 3]) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&rpy_matrix(rpy[0], rpy[1], rpy[2]));
    m.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&Vector3::from(xyz));
    m
}

/// Rotation by `angle` about the unit `axis` (Rodrigues).
fn rotation(axis: Vector3<f64>, angle: f64) -> Matrix4<f64> {
    let k = axis.cross_matrix();
    let r = Matrix3::identity() + k * angle.sin() + k * k * (1.0 - angle.cos());
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m
}

fn translation(v: Vector3<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&v);
    m
}

fn as_matrix(pose: &Isometry3<f64>) -> Matrix4<f64> {
    pose.to_homogeneous()
}

/// The fixture chain (`tests/fixtures/chain.urdf`) composed by hand from its numbers.
fn fixture_frames(q: &[f64]) -> Vec<(&'static str, Matrix4<f64>)> {
    let link1 = origin([0.0, 0.0, 0.1], [0.0; 3]) * rotation(Vector3::z(), q[0]);
    let sensor = link1 * origin([0.05, 0.0, 0.2], [0.0, 0.0, 1.0]);
    let link2 =
        link1 * origin([0.0, 0.0, 0.3], [0.4, -0.2, 0.1]) * translation(Vector3::x() * q[1]);
    let link2b = link2 * origin([0.3, 0.0, 0.05], [0.5, 0.0, -0.7]);
    let axis3 = Vector3::new(0.0, 1.0, 1.0).normalize();
    let link3 = link2b * origin([0.0, 0.05, 0.05], [-0.3, 0.6, 0.2]) * rotation(axis3, q[2]);
    let tool = link3 * origin([0.0, 0.0, 0.3], [0.0, 0.5, 0.0]);
    vec![
        ("base", Matrix4::identity()),
        ("link1", link1),
        ("sensor", sensor),
        ("link2", link2),
        ("link2b", link2b),
        ("link3", link3),
        ("tool", tool),
    ]
}

#[test]
fn fixture_chain_structure() {
    let model = fixture_chain();
    assert_eq!(model.name, "fixture_chain");
    assert_eq!(model.joint_names(), ["joint1", "joint2", "joint3"]);
    let kinds: Vec<_> = model.joints.iter().map(|j| j.kind).collect();
    assert_eq!(
        kinds,
        [
            JointKind::Revolute,
            JointKind::Prismatic,
            JointKind::Continuous
        ]
    );
    let bodies: Vec<_> = model.links.iter().map(|l| l.merged_links.clone()).collect();
    assert_eq!(
        bodies,
        [
            vec!["base"],
            vec!["link1", "sensor"],
            vec!["link2", "link2b"],
            vec!["link3", "tool"]
        ]
    );
    assert_eq!(model.end_effector.name, "tool");
    assert_eq!(model.end_effector.link, 3);
    let limits = model.joints[1].limits;
    assert_eq!(
        (limits.lower, limits.upper, limits.velocity),
        (-0.1, 0.2, 0.5)
    );
    assert!(model.joints[2].limits.lower.is_infinite());
    assert!(
        (model.joints[2].axis.into_inner() - Vector3::new(0.0, 1.0, 1.0).normalize()).norm()
            < 1e-15
    );
    // Shapes per body: base box; link1 cylinder + sensor sphere; link2 capsule + cube hull +
    // link2b sphere; link3 tetrahedron + octahedron + tool sphere.
    let counts: Vec<_> = model.links.iter().map(|l| l.shapes.len()).collect();
    assert_eq!(counts, [1, 2, 3, 3]);
    for link in &model.links {
        assert_eq!(link.merged_links.len(), link.merged_link_frames.len());
        assert!(link.bounding_sphere.is_some());
    }
}

#[test]
fn fixture_chain_frames_match_hand_composition() {
    let model = fixture_chain();
    let mut data = KinematicsData::new(&model);
    let mut rng = Rng::new(7);
    for _ in 0..200 {
        let q = rng.configuration(&model);
        model.forward_kinematics(&q, &mut data).unwrap();
        for (name, expected) in fixture_frames(&q) {
            let ours = as_matrix(&model.link_frame(name, &data).unwrap());
            assert!(
                (ours - expected).abs().max() < 1e-12,
                "{name} at q = {q:?}: ours\n{ours}expected\n{expected}"
            );
        }
        let tool = fixture_frames(&q)[6].1;
        assert!((as_matrix(&data.end_effector_pose) - tool).abs().max() < 1e-12);
        // Joint axes and origins in the world, as the Jacobian uses them.
        let frames = fixture_frames(&q);
        let joint3_frame = frames[4].1 * origin([0.0, 0.05, 0.05], [-0.3, 0.6, 0.2]);
        let axis = joint3_frame.fixed_view::<3, 3>(0, 0) * Vector3::new(0.0, 1.0, 1.0).normalize();
        assert!((data.joint_axes[2] - axis).norm() < 1e-12);
        let at = joint3_frame.fixed_view::<3, 1>(0, 3).into_owned();
        assert!((data.joint_origins[2].coords - at).norm() < 1e-12);
    }
}

/// The angular velocity that turns `r0` into `r1` in time 1 (small rotations), world frame.
fn rotation_rate(r1: &UnitQuaternion<f64>, r0: &UnitQuaternion<f64>) -> Vector3<f64> {
    (r1 * r0.inverse()).scaled_axis()
}

/// Checks the full Jacobian at random points of every link against central differences of
/// the forward kinematics, and the linear and end-effector Jacobians against the full one.
fn check_jacobians_by_finite_differences(model: &RobotModel, seed: u64, samples: usize) {
    let n = model.dof();
    let mut rng = Rng::new(seed);
    let mut data = KinematicsData::new(model);
    let mut plus = KinematicsData::new(model);
    let mut minus = KinematicsData::new(model);
    let mut full = Matrix6xX::zeros(n);
    let mut linear = Matrix3xX::zeros(n);
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for _ in 0..samples {
        let q = rng.configuration(model);
        model.forward_kinematics(&q, &mut data).unwrap();
        for link in 0..model.links.len() {
            // A point fixed to the link, up to 0.3 m from its origin.
            let local = Point3::new(
                rng.uniform(-0.3, 0.3),
                rng.uniform(-0.3, 0.3),
                rng.uniform(-0.3, 0.3),
            );
            let point = data.link_poses[link] * local;
            model.jacobian(&data, link, &point, &mut full).unwrap();
            model
                .linear_jacobian(&data, link, &point, &mut linear)
                .unwrap();
            assert_eq!(linear, full.fixed_rows::<3>(0).into_owned());
            for j in 0..n {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[j] += h;
                qm[j] -= h;
                model.forward_kinematics(&qp, &mut plus).unwrap();
                model.forward_kinematics(&qm, &mut minus).unwrap();
                let velocity =
                    (plus.link_poses[link] * local - minus.link_poses[link] * local) / (2.0 * h);
                let omega = rotation_rate(
                    &plus.link_poses[link].rotation,
                    &minus.link_poses[link].rotation,
                ) / (2.0 * h);
                let error = (velocity - full.fixed_view::<3, 1>(0, j))
                    .norm()
                    .max((omega - full.fixed_view::<3, 1>(3, j)).norm());
                worst = worst.max(error);
                assert!(
                    error < 1e-7,
                    "{}: link {link} joint {j} at q = {q:?}: finite differences {velocity:?} \
                     {omega:?}, Jacobian column {:?}",
                    model.name,
                    full.column(j)
                );
            }
        }
        let mut ee = Matrix3xX::zeros(n);
        model.end_effector_linear_jacobian(&data, &mut ee).unwrap();
        let point = data.end_effector_position();
        model
            .linear_jacobian(&data, model.end_effector.link, &point, &mut linear)
            .unwrap();
        assert_eq!(ee, linear);
    }
    println!(
        "{}: worst Jacobian vs finite differences {worst:.2e}",
        model.name
    );
}

#[test]
fn fixture_jacobians_match_finite_differences() {
    check_jacobians_by_finite_differences(&fixture_chain(), 11, 100);
}

#[test]
fn iiwa14_jacobians_match_finite_differences() {
    check_jacobians_by_finite_differences(&iiwa14(), 12, 100);
}

#[test]
fn pybullet_models_jacobians_match_finite_differences() {
    let data = pybullet_data();
    let kuka =
        RobotModel::from_urdf_file(data.join("kuka_iiwa/model.urdf"), &UrdfOptions::default())
            .unwrap();
    check_jacobians_by_finite_differences(&kuka, 13, 50);
    let panda = RobotModel::from_urdf_file(
        data.join("franka_panda/panda.urdf"),
        &UrdfOptions {
            tip_link: Some("panda_grasptarget".into()),
            ..UrdfOptions::default()
        },
    )
    .unwrap();
    assert_eq!(panda.dof(), 7);
    check_jacobians_by_finite_differences(&panda, 14, 50);
}

#[test]
fn jacobian_columns_of_joints_past_the_link_are_zero() {
    let model = iiwa14();
    let mut data = KinematicsData::new(&model);
    model
        .forward_kinematics(&Rng::new(3).configuration(&model), &mut data)
        .unwrap();
    let mut full = Matrix6xX::zeros(model.dof());
    for link in 0..model.links.len() {
        let point = data.link_poses[link] * Point3::new(0.1, 0.0, 0.05);
        model.jacobian(&data, link, &point, &mut full).unwrap();
        for j in 0..model.dof() {
            assert_eq!(
                full.column(j).norm() == 0.0,
                j >= link,
                "link {link} joint {j}"
            );
        }
    }
    let err = model
        .jacobian(&data, model.links.len(), &Point3::origin(), &mut full)
        .unwrap_err();
    assert_eq!(err.field().unwrap(), "link");
    let err = model
        .jacobian(&data, 3, &Point3::new(0.0, f64::NAN, 0.0), &mut full)
        .unwrap_err();
    assert_eq!(err.field().unwrap(), "point[1]");
    let mut linear = Matrix3xX::zeros(model.dof());
    let other = fixture_chain();
    let err = model
        .linear_jacobian(
            &KinematicsData::new(&other),
            3,
            &Point3::origin(),
            &mut linear,
        )
        .unwrap_err();
    assert_eq!(err.field().unwrap(), "data");
}

/// `KinematicsData` is plain public data: one made for another robot, or with a vector a caller
/// shortened, is resized by the forward kinematics (no panic) and gives the same frames as a
/// fresh one.
#[test]
fn forward_kinematics_resizes_data_made_for_another_model() {
    let model = iiwa14();
    let q = Rng::new(5).configuration(&model);
    let mut fresh = KinematicsData::new(&model);
    model.forward_kinematics(&q, &mut fresh).unwrap();
    let mut shortened = KinematicsData::new(&model);
    shortened.joint_axes.pop();
    let mut others = [KinematicsData::new(&fixture_chain()), shortened];
    for (case, data) in others.iter_mut().enumerate() {
        model.forward_kinematics(&q, data).unwrap();
        assert_eq!(data.link_poses, fresh.link_poses, "case {case}");
        assert_eq!(data.joint_origins, fresh.joint_origins, "case {case}");
        assert_eq!(data.joint_axes, fresh.joint_axes, "case {case}");
        assert_eq!(
            data.end_effector_pose, fresh.end_effector_pose,
            "case {case}"
        );
    }
}

fn vector(value: &serde_json::Value) -> Vec<f64> {
    value
        .as_array()
        .expect("an array")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect()
}

/// Compares every link frame and every Jacobian of a PyBullet reference file with ours.
fn check_against_pybullet(file: &str) {
    let reference = reference(file);
    let urdf = reference_urdf(reference["urdf"].as_str().expect("urdf"));
    let options = UrdfOptions {
        base_link: reference["base_link"].as_str().map(str::to_string),
        tip_link: reference["tip_link"].as_str().map(str::to_string),
        ..UrdfOptions::default()
    };
    let model = RobotModel::from_urdf_file(&urdf, &options)
        .unwrap_or_else(|e| panic!("{file}: {}: {e}", urdf.display()));
    let names: Vec<String> = reference["joint_names"]
        .as_array()
        .expect("joint_names")
        .iter()
        .map(|v| v.as_str().expect("a name").to_string())
        .collect();
    assert_eq!(model.joint_names(), names, "{file}: joint order");
    let samples = reference["samples"].as_array().expect("samples");
    assert!(
        samples.len() >= 1000,
        "{file}: only {} samples",
        samples.len()
    );
    let mut data = KinematicsData::new(&model);
    let mut full = Matrix6xX::zeros(model.dof());
    let (mut worst_pose, mut worst_jacobian) = (0.0f64, 0.0f64);
    let mut links_seen = std::collections::BTreeSet::new();
    for (s, sample) in samples.iter().enumerate() {
        let q = vector(&sample["q"]);
        model.forward_kinematics(&q, &mut data).unwrap();
        for (name, frame) in sample["links"].as_object().expect("links") {
            let ours = model
                .link_frame(name, &data)
                .unwrap_or_else(|e| panic!("{file} sample {s}: {e}"));
            let p = vector(&frame["position"]);
            let position_error = (ours.translation.vector - Vector3::new(p[0], p[1], p[2])).norm();
            let xyzw = vector(&frame["quaternion_xyzw"]);
            let theirs = UnitQuaternion::from_quaternion(Quaternion::new(
                xyzw[3], xyzw[0], xyzw[1], xyzw[2],
            ));
            // q and -q are the same rotation.
            let rotation_error = ours.rotation.angle_to(&theirs);
            let error = position_error.max(rotation_error);
            worst_pose = worst_pose.max(error);
            assert!(
                error < 1e-9,
                "{file} sample {s} link {name}: position error {position_error:.2e}, rotation \
                 error {rotation_error:.2e} at q = {q:?}"
            );
            links_seen.insert(name.clone());
        }
        for jacobian in sample["jacobians"].as_array().expect("jacobians") {
            let name = jacobian["link"].as_str().expect("link");
            let (link, _) = model.description_link(name).unwrap();
            let p = vector(&jacobian["point"]);
            model
                .jacobian(&data, link, &Point3::new(p[0], p[1], p[2]), &mut full)
                .unwrap();
            for (block, key) in [(0, "linear"), (3, "angular")] {
                for (row, values) in jacobian[key].as_array().expect(key).iter().enumerate() {
                    for (col, theirs) in vector(values).iter().enumerate() {
                        let error = (full[(block + row, col)] - theirs).abs();
                        worst_jacobian = worst_jacobian.max(error);
                        assert!(
                            error < 1e-9,
                            "{file} sample {s} link {name}: {key}[{row}][{col}] ours {} \
                             PyBullet {theirs}",
                            full[(block + row, col)]
                        );
                    }
                }
            }
        }
    }
    // Every body and the end effector are compared (links folded in off the chain, such as
    // the panda's grasp target fixed to its hand, only where the reference has them).
    for name in model
        .links
        .iter()
        .map(|l| &l.name)
        .chain([&model.end_effector.name])
    {
        assert!(
            links_seen.contains(name),
            "{file}: link {name} never compared"
        );
    }
    println!(
        "{file}: {} samples, worst pose error {worst_pose:.2e}, worst Jacobian error \
         {worst_jacobian:.2e}",
        samples.len()
    );
}

#[test]
fn iiwa14_matches_pybullet() {
    check_against_pybullet("kinematics_iiwa14.json");
}

#[test]
fn pybullet_kuka_iiwa_matches_pybullet() {
    check_against_pybullet("kinematics_kuka_iiwa.json");
}

#[test]
fn panda_matches_pybullet() {
    check_against_pybullet("kinematics_panda.json");
}

/// The 6 x n Jacobian (linear and angular rows) of the xarm6 at a point of a random link and of
/// the tip, on 1000 seeded configurations, to 1e-9.
#[test]
fn xarm6_matches_pybullet() {
    check_against_pybullet("kinematics_xarm6.json");
}

#[test]
fn model_is_shared_across_threads_with_own_data() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<RobotModel>();
    let model = iiwa14();
    let configurations: Vec<Vec<f64>> = {
        let mut rng = Rng::new(21);
        (0..200).map(|_| rng.configuration(&model)).collect()
    };
    let evaluate = |model: &RobotModel| -> Vec<(Isometry3<f64>, Matrix6xX<f64>)> {
        let mut data = KinematicsData::new(model);
        let mut jacobian = Matrix6xX::zeros(model.dof());
        configurations
            .iter()
            .map(|q| {
                model.forward_kinematics(q, &mut data).unwrap();
                let point = data.end_effector_position();
                model
                    .jacobian(&data, model.end_effector.link, &point, &mut jacobian)
                    .unwrap();
                (data.end_effector_pose, jacobian.clone())
            })
            .collect()
    };
    let serial = evaluate(&model);
    let results: Vec<_> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..4).map(|_| scope.spawn(|| evaluate(&model))).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for result in results {
        assert_eq!(result, serial);
    }
}

/// The end-effector Jacobian of a model whose end-effector link is out of range, or of data made
/// for another model, is an error naming the cause (it used to be a silent zero matrix).
#[test]
fn end_effector_jacobian_of_an_inconsistent_model_is_an_error() {
    let model = iiwa14();
    let mut data = KinematicsData::new(&model);
    model
        .forward_kinematics(&Rng::new(8).configuration(&model), &mut data)
        .unwrap();
    let mut checked = Matrix3xX::zeros(model.dof());
    model
        .end_effector_linear_jacobian(&data, &mut checked)
        .unwrap();
    let mut linear = Matrix3xX::zeros(model.dof());
    model
        .linear_jacobian(
            &data,
            model.end_effector.link,
            &data.end_effector_position(),
            &mut linear,
        )
        .unwrap();
    assert_eq!(checked, linear);
    assert!(checked.norm() > 0.1);

    let mut broken = model.clone();
    broken.end_effector.link = broken.links.len();
    let err = broken
        .end_effector_linear_jacobian(&data, &mut checked)
        .unwrap_err();
    assert_eq!(err.field().unwrap(), "end_effector.link", "{err}");
    let other = fixture_chain();
    let err = model
        .end_effector_linear_jacobian(&KinematicsData::new(&other), &mut checked)
        .unwrap_err();
    assert_eq!(err.field().unwrap(), "data", "{err}");
}
