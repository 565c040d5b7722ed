//! Symptom: in the clutter benchmark the panda (loaded with `tip=panda_hand`) collided in about
//! a third of the runs, nearly always with a finger, while the iiwa and the xarm6 did not.
//! Cause: the loader kept only links fixed to the chain; the fingers hang off the hand through
//! prismatic joints, so the model had no finger shapes and nothing avoided them.
//! Fix: a subtree off the chain through a movable joint joins its body held at the joint's
//! zero position (the fingers at rest), so its links are avoided where they stand.

mod common;

use linkavoid::{link_obstacle_proximity, KinematicsData, Obstacle, RobotModel, UrdfOptions};

fn panda() -> RobotModel {
    RobotModel::from_urdf_file(
        common::pybullet_data().join("franka_panda/panda.urdf"),
        &UrdfOptions {
            base_link: Some("panda_link0".into()),
            tip_link: Some("panda_hand".into()),
            ..UrdfOptions::default()
        },
    )
    .expect("the panda loads with tip=panda_hand")
}

#[test]
fn the_fingers_past_the_tip_are_part_of_the_hand() {
    let model = panda();
    let hand = model.links.last().expect("links");
    for finger in ["panda_leftfinger", "panda_rightfinger"] {
        assert!(
            hand.shapes.iter().any(|s| s.source_link == finger),
            "{finger} has no shape in the hand body: {:?}",
            hand.shapes
                .iter()
                .map(|s| &s.source_link)
                .collect::<Vec<_>>()
        );
    }
}

#[test]
fn an_obstacle_at_a_finger_is_seen() {
    let model = panda();
    let mut data = KinematicsData::new(&model);
    let q = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8];
    model.forward_kinematics(&q, &mut data).unwrap();
    // The left finger's frame at rest, in the world.
    let finger = model
        .link_frame("panda_leftfinger", &data)
        .expect("the finger is a link of the model");
    // A small sphere 2 cm along the finger (its pad), which the hand alone does not reach.
    let pad = finger * nalgebra::Point3::new(0.0, 0.0, 0.02);
    let obstacles = [Obstacle::sphere(pad, 0.005)];
    let mut pairs = Vec::new();
    link_obstacle_proximity(&model, &data, &obstacles, 0.2, &mut pairs);
    let closest = pairs
        .iter()
        .map(|p| p.distance)
        .fold(f64::INFINITY, f64::min);
    assert!(
        closest < 0.0,
        "the sphere inside the finger reads {closest} m"
    );
}
