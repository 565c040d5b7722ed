//! Arms shipped with a gripper, straight from PyBullet's data and with no edit of their files,
//! served by the real `linkavoid-server` through `--robot NAME=FILE,tip=...,base=...,package=...`
//! and described by `GetRobot` (tip link and its offset).
//!
//! The files come from the `pybullet_data` folder of the Python environment's pybullet (the
//! worktree's `.venv`, else `python3`); without pybullet each test says so and passes.
//! Expected offsets are read off the URDF files (the fixed joints' `<origin>` between the last
//! moving link and the tip), cited at each test.

mod common;

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use common::ServerProcess;

use linkavoid_proto::v1 as pb;
use linkavoid_proto::v1::link_avoidance_client::LinkAvoidanceClient;

/// PyBullet's data folder, or `None` (with the reason printed) when pybullet is absent.
fn pybullet_data() -> Option<PathBuf> {
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    let python = if venv.exists() {
        venv
    } else {
        PathBuf::from("python3")
    };
    let output = Command::new(&python)
        .args([
            "-c",
            "import pybullet_data; print(pybullet_data.getDataPath())",
        ])
        .output();
    match output {
        Ok(out) if out.status.success() => {
            Some(PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
        }
        _ => {
            eprintln!(
                "skipped: pybullet is not installed for {} (bash scripts/setup-env installs it)",
                python.display()
            );
            None
        }
    }
}

/// Starts the server with `robot` as its only `--robot`; `Err(stderr)` if it stops instead
/// (with the exit code of a refused start, 2).
fn serve(robot: &str) -> Result<ServerProcess, String> {
    ServerProcess::spawn(&["--no-default-robot", "--robot", robot]).map_err(|(stderr, code)| {
        assert_eq!(code, Some(2), "{stderr}");
        stderr
    })
}

fn get_robot(server: &ServerProcess, name: &str) -> pb::Robot {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let channel = tonic::transport::Channel::from_shared(format!("http://{}", server.address))
            .unwrap()
            .timeout(Duration::from_secs(10))
            .connect()
            .await
            .unwrap();
        LinkAvoidanceClient::new(channel)
            .get_robot(pb::GetRobotRequest {
                name: name.to_string(),
            })
            .await
            .unwrap()
            .into_inner()
    })
}

fn assert_close(got: &[f64], expected: &[f64], what: &str) {
    assert_eq!(got.len(), expected.len(), "{what}: {got:?}");
    for (g, e) in got.iter().zip(expected) {
        assert!(
            (g - e).abs() < 1e-9,
            "{what}: got {got:?}, expected {expected:?}"
        );
    }
}

/// The quaternion [x, y, z, w] of a rotation by `angle` about z.
fn about_z(angle: f64) -> [f64; 4] {
    [0.0, 0.0, (angle / 2.0).sin(), (angle / 2.0).cos()]
}

/// Quaternions q and -q are the same rotation.
fn assert_same_rotation(got: &[f64], expected: [f64; 4], what: &str) {
    let dot: f64 = got.iter().zip(expected).map(|(g, e)| g * e).sum();
    let sign = dot.signum();
    let flipped: Vec<f64> = expected.iter().map(|e| sign * e).collect();
    assert_close(got, &flipped, what);
}

fn moving_joints(robot: &pb::Robot) -> Vec<&str> {
    robot.joints.iter().map(|j| j.name.as_str()).collect()
}

#[test]
fn panda_with_its_hand_asks_for_the_tip_option_by_name() {
    let Some(data) = pybullet_data() else { return };
    let urdf = data.join("franka_panda/panda.urdf");
    let Err(stderr) = serve(&format!("panda={}", urdf.display())) else {
        panic!("the panda's tree has several leaves; it cannot load without a tip");
    };
    assert!(stderr.contains("leaves"), "{stderr}");
    assert!(stderr.contains("tip= of --robot"), "{stderr}");
}

#[test]
fn panda_loads_with_its_hand_as_tip() {
    let Some(data) = pybullet_data() else { return };
    let urdf = data.join("franka_panda/panda.urdf");
    let server = serve(&format!("panda={},tip=panda_hand", urdf.display())).unwrap();
    let robot = get_robot(&server, "panda");
    assert_eq!(
        moving_joints(&robot),
        (1..=7)
            .map(|i| format!("panda_joint{i}"))
            .collect::<Vec<_>>()
    );
    let tip = robot.end_effector.unwrap();
    assert_eq!(tip.name, "panda_hand");
    assert_eq!(robot.links[tip.link as usize].name, "panda_link7");
    let offset = tip.offset.unwrap();
    // panda.urdf: panda_joint8 (fixed) origin xyz="0 0 0.107", then panda_hand_joint (fixed)
    // rpy="0 0 -0.785398163397".
    assert_close(&offset.position, &[0.0, 0.0, 0.107], "panda_hand position");
    assert_same_rotation(
        &offset.orientation,
        // The file's -0.785398163397 is -pi/4 to 12 digits.
        about_z(-std::f64::consts::FRAC_PI_4),
        "panda_hand orientation",
    );
}

#[test]
fn panda_loads_with_its_flange_as_tip_and_an_explicit_base() {
    let Some(data) = pybullet_data() else { return };
    let panda = data.join("franka_panda");
    // package=: panda.urdf names its meshes package://meshes/..., found under franka_panda/.
    let server = serve(&format!(
        "panda={},tip=panda_link8,base=panda_link0,package={}",
        panda.join("panda.urdf").display(),
        panda.display()
    ))
    .unwrap();
    let robot = get_robot(&server, "panda");
    assert_eq!(robot.joints.len(), 7);
    assert_eq!(robot.links[0].name, "panda_link0");
    let tip = robot.end_effector.unwrap();
    assert_eq!(tip.name, "panda_link8");
    let offset = tip.offset.unwrap();
    // panda.urdf: panda_joint8 (fixed) origin xyz="0 0 0.107" rpy="0 0 0".
    assert_close(&offset.position, &[0.0, 0.0, 0.107], "panda_link8 position");
    assert_same_rotation(&offset.orientation, about_z(0.0), "panda_link8 orientation");
}

#[test]
fn xarm6_with_gripper_loads_with_the_gripper_base_as_tip() {
    let Some(data) = pybullet_data() else { return };
    let xarm = data.join("xarm");
    let server = serve(&format!(
        "xarm6={},tip=xarm_gripper_base_link,base=link_base,package={}",
        xarm.join("xarm6_with_gripper.urdf").display(),
        xarm.display()
    ))
    .unwrap();
    let robot = get_robot(&server, "xarm6");
    assert_eq!(
        moving_joints(&robot),
        (1..=6).map(|i| format!("joint{i}")).collect::<Vec<_>>()
    );
    assert_eq!(robot.links[0].name, "link_base");
    let tip = robot.end_effector.unwrap();
    assert_eq!(tip.name, "xarm_gripper_base_link");
    assert_eq!(robot.links[tip.link as usize].name, "link6");
    // xarm6_with_gripper.urdf: gripper_fix (fixed) origin xyz="0 0 0" rpy="0 0 0".
    let offset = tip.offset.unwrap();
    assert_close(&offset.position, &[0.0; 3], "gripper position");
    assert_same_rotation(&offset.orientation, about_z(0.0), "gripper orientation");
    // The gripper's links hang off link6 through fixed or finger joints; only the fixed one
    // joins the last body.
    assert!(robot.links[6]
        .merged_links
        .contains(&"xarm_gripper_base_link".to_string()));
}

#[test]
fn every_kuka_with_gripper_urdf_loads_with_a_tip() {
    let Some(data) = pybullet_data() else { return };
    // PyBullet 3.2.7 ships the kuka with its gripper as SDF only (kuka_with_gripper*.sdf); any
    // URDF of it a later release adds must load too.
    let urdfs: Vec<PathBuf> = std::fs::read_dir(data.join("kuka_iiwa"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy();
            name.starts_with("kuka_with_gripper") && name.ends_with(".urdf")
        })
        .collect();
    if urdfs.is_empty() {
        eprintln!("no kuka_iiwa/kuka_with_gripper*.urdf in this pybullet (SDF only)");
    }
    for urdf in urdfs {
        let server = serve(&format!("kuka={},tip=lbr_iiwa_link_7", urdf.display())).unwrap();
        let robot = get_robot(&server, "kuka");
        assert_eq!(robot.joints.len(), 7, "{}", urdf.display());
        assert_eq!(robot.end_effector.unwrap().name, "lbr_iiwa_link_7");
    }
}
