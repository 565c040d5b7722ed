//! Bad input gets a typed error that says what and where, and nothing panics: missing and
//! malformed descriptions, meshes that cannot be found or read, unknown links, unsupported
//! joints, ambiguous tips, bad joint positions and bad obstacles. Also the mesh readers (STL
//! binary and ASCII, OBJ), `scale` and `package://` on the good path.

mod common;

use std::path::Path;

use common::{fixture, fixture_chain, fixture_options};
use linkavoid::mesh::read_vertices;
use linkavoid::proximity::link_obstacle_proximity_checked;
use linkavoid::{Error, KinematicsData, Obstacle, ObstacleShape, RobotModel, UrdfOptions};
use nalgebra::{Isometry3, Point3, Vector3};

/// A one-joint robot whose child link has the given collision element.
fn one_link(collision: &str) -> String {
    format!(
        r#"<robot name="one">
  <link name="base"/>
  <link name="arm"><collision>{collision}</collision></link>
  <joint name="j" type="continuous"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/></joint>
</robot>"#
    )
}

fn load(text: &str) -> linkavoid::Result<RobotModel> {
    RobotModel::from_urdf_str(text, &fixture(""), &fixture_options(None))
}

fn load_err(text: &str) -> Error {
    load(text).expect_err("the description must be refused")
}

#[test]
fn missing_file_is_a_read_error_naming_it() {
    let err =
        RobotModel::from_urdf_file(fixture("absent.urdf"), &UrdfOptions::default()).unwrap_err();
    let Error::UrdfRead { path, reason } = &err else {
        panic!("{err:?}")
    };
    assert!(path.ends_with("absent.urdf"), "{path}");
    assert!(reason.contains("No such file"), "{reason}");
}

#[test]
fn malformed_xml_is_a_read_error_naming_the_file() {
    let err =
        RobotModel::from_urdf_file(fixture("malformed.urdf"), &UrdfOptions::default()).unwrap_err();
    assert!(
        matches!(&err, Error::UrdfRead { path, .. } if path.ends_with("malformed.urdf")),
        "{err:?}"
    );
    let err = load_err("this is not XML at all");
    assert!(matches!(err, Error::UrdfRead { .. }), "{err:?}");
    let err = load_err("");
    assert!(matches!(err, Error::UrdfRead { .. }), "{err:?}");
}

#[test]
fn unsupported_joint_type_names_the_joint_and_type() {
    let text = one_link("<geometry><sphere radius=\"0.1\"/></geometry>")
        .replace("type=\"continuous\"", "type=\"floating\"");
    let err = load_err(&text);
    let Error::UrdfInvalid { reason, .. } = &err else {
        panic!("{err:?}")
    };
    assert!(
        reason.contains("joint 'j'") && reason.contains("floating"),
        "{reason}"
    );
    for kind in ["planar", "spherical"] {
        let err = load_err(&text.replace("floating", kind));
        assert!(err.to_string().contains(kind), "{err}");
    }
}

#[test]
fn several_leaves_without_a_tip_names_the_leaves() {
    let err =
        RobotModel::from_urdf_file(fixture("chain.urdf"), &fixture_options(None)).unwrap_err();
    let Error::UrdfInvalid { path, reason } = &err else {
        panic!("{err:?}")
    };
    assert!(path.ends_with("chain.urdf"), "{path}");
    assert!(
        reason.contains("2 leaves") && reason.contains("sensor") && reason.contains("tool"),
        "{reason}"
    );
    // Choosing the tip resolves it; choosing the other leaf gives another chain.
    let to_sensor =
        RobotModel::from_urdf_file(fixture("chain.urdf"), &fixture_options(Some("sensor")))
            .unwrap();
    assert_eq!(to_sensor.dof(), 1);
    assert_eq!(to_sensor.end_effector.name, "sensor");
}

#[test]
fn unknown_base_or_tip_lists_the_links() {
    for options in [
        fixture_options(Some("gripper")),
        UrdfOptions {
            base_link: Some("gripper".into()),
            ..fixture_options(Some("tool"))
        },
    ] {
        let err = RobotModel::from_urdf_file(fixture("chain.urdf"), &options).unwrap_err();
        let Error::UnknownLink { name, known } = &err else {
            panic!("{err:?}")
        };
        assert_eq!(name, "gripper");
        assert!(
            known.contains("link2b") && known.contains("tool"),
            "{known}"
        );
    }
    let model = fixture_chain();
    let err = model.link_index("nowhere").unwrap_err();
    assert!(matches!(err, Error::UnknownLink { .. }), "{err:?}");
    let data = KinematicsData::new(&model);
    assert!(model.link_frame("nowhere", &data).is_err());
}

#[test]
fn base_and_tip_are_selectable() {
    let options = UrdfOptions {
        base_link: Some("link1".into()),
        ..fixture_options(Some("link3"))
    };
    let model = RobotModel::from_urdf_file(fixture("chain.urdf"), &options).unwrap();
    assert_eq!(model.joint_names(), ["joint2", "joint3"]);
    assert_eq!(model.links[0].merged_links, ["link1", "sensor"]);
    // The tip's fixed subtree (the tool) still moves with the last body.
    assert_eq!(model.links[2].merged_links, ["link3", "tool"]);
    assert_eq!(model.end_effector.offset, Isometry3::identity());
    // A tip that is not below the base.
    let options = UrdfOptions {
        base_link: Some("link2".into()),
        ..fixture_options(Some("sensor"))
    };
    let err = RobotModel::from_urdf_file(fixture("chain.urdf"), &options).unwrap_err();
    assert!(err.to_string().contains("does not descend"), "{err}");
    // A chain with no actuated joint.
    let options = UrdfOptions {
        base_link: Some("link1".into()),
        ..fixture_options(Some("sensor"))
    };
    let err = RobotModel::from_urdf_file(fixture("chain.urdf"), &options).unwrap_err();
    assert!(err.to_string().contains("no actuated joint"), "{err}");
}

#[test]
fn bad_descriptions_say_what_is_wrong() {
    let sphere = "<geometry><sphere radius=\"0.1\"/></geometry>";
    let cases = [
        (
            one_link(sphere).replace("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"0 0 0\"/>"),
            "axis must not be zero",
        ),
        (
            one_link(sphere).replace(
                "type=\"continuous\"",
                "type=\"revolute\"><limit lower=\"1\" upper=\"-1\" velocity=\"1\" effort=\"1\"/",
            ),
            "lower <= upper",
        ),
        (
            one_link("<geometry><sphere radius=\"-0.1\"/></geometry>"),
            "link 'arm' collision 0: sphere radius must be positive, got -0.1",
        ),
        (
            one_link("<geometry><box size=\"0.1 0 0.1\"/></geometry>"),
            "box size y must be positive",
        ),
        (
            one_link("<geometry><cylinder radius=\"0.1\" length=\"-1\"/></geometry>"),
            "cylinder length must be positive",
        ),
        (
            one_link("<geometry><capsule radius=\"0\" length=\"1\"/></geometry>"),
            "capsule radius must be positive",
        ),
        (
            one_link(sphere).replace(
                "<link name=\"base\"/>",
                "<link name=\"base\"/><link name=\"base\"/>",
            ),
            "link 'base' is defined twice",
        ),
        (
            one_link(sphere).replace("<child link=\"arm\"/>", "<child link=\"hand\"/>"),
            "names link 'hand'",
        ),
    ];
    for (text, expected) in cases {
        let err = load_err(&text);
        assert!(
            matches!(err, Error::UrdfInvalid { .. }) && err.to_string().contains(expected),
            "expected '{expected}', got {err:?}"
        );
        assert!(err.to_string().starts_with("<urdf text>: "), "{err}");
    }
}

fn mesh_err(filename: &str, scale: &str) -> Error {
    load_err(&one_link(&format!(
        "<geometry><mesh filename=\"{filename}\" {scale}/></geometry>"
    )))
}

#[test]
fn unreadable_meshes_name_the_file_and_the_link() {
    let cases = [
        ("meshes/absent.stl", "", "absent.stl", "No such file"),
        (
            "meshes/garbage.stl",
            "",
            "garbage.stl",
            "neither a binary STL",
        ),
        ("meshes/broken.obj", "", "broken.obj", "line 2: bad vertex"),
        ("meshes/flat.obj", "", "flat.obj", "span no volume"),
        (
            "meshes/cube_binary.stl",
            "scale=\"1 0 1\"",
            "cube_binary.stl",
            "scale",
        ),
        ("meshes/cube.dae", "", "cube.dae", ""),
        (
            "package://no_such_package/meshes/x.stl",
            "",
            "package://no_such_package/meshes/x.stl",
            "package 'no_such_package'",
        ),
    ];
    for (filename, scale, path_end, reason_part) in cases {
        let err = mesh_err(filename, scale);
        let Error::Mesh { path, reason } = &err else {
            panic!("{filename}: {err:?}")
        };
        assert!(path.ends_with(path_end), "{filename}: path {path}");
        assert!(reason.contains(reason_part), "{filename}: {reason}");
        assert!(
            reason.contains("link 'arm' collision 0"),
            "{filename}: {reason}"
        );
    }
}

#[test]
fn mesh_readers_read_every_format() {
    let cube = read_vertices(&fixture("meshes/cube_binary.stl")).unwrap();
    assert_eq!(cube.len(), 36); // 12 triangles, vertices repeated
    assert!(cube.iter().all(|p| p.coords.abs().max() == 0.5));
    let tetra = read_vertices(&fixture("meshes/tetra_ascii.stl")).unwrap();
    assert_eq!(tetra.len(), 12);
    let octa = read_vertices(&fixture("packages/fixture_parts/meshes/octahedron.obj")).unwrap();
    assert_eq!(octa.len(), 6);
    assert!(read_vertices(Path::new("/nonexistent/x.obj")).is_err());
}

#[test]
fn meshes_are_scaled_hulls_found_relative_and_through_packages() {
    let model = fixture_chain();
    // link2's second shape: the unit cube scaled by (0.1, 0.2, 0.3), at x = 0.25.
    let cube = &model.links[2].shapes[1];
    let aabb = cube.shape.compute_aabb(&cube.pose);
    assert!((aabb.mins.coords - Vector3::new(0.2, -0.1, -0.15)).norm() < 1e-6);
    assert!((aabb.maxs.coords - Vector3::new(0.3, 0.1, 0.15)).norm() < 1e-6);
    assert_eq!(
        cube.shape.as_convex_polyhedron().map(|h| h.points().len()),
        Some(8)
    );
    // link3: the tetrahedron (scale 0.2) and the octahedron from package://fixture_parts.
    let octa = &model.links[3].shapes[1];
    let hull = octa.shape.as_convex_polyhedron().unwrap();
    assert_eq!(hull.points().len(), 6);
    let extents: Vec<f64> = hull.points().iter().map(|p| p.coords.norm()).collect();
    assert!(extents.iter().any(|e| (e - 0.1).abs() < 1e-9));
    assert!(extents.iter().any(|e| (e - 0.05).abs() < 1e-9));
    // Without the package path the package is found in no folder above the fixture.
    let err = RobotModel::from_urdf_file(
        fixture("chain.urdf"),
        &UrdfOptions {
            tip_link: Some("tool".into()),
            ..UrdfOptions::default()
        },
    )
    .unwrap_err();
    assert!(
        matches!(&err, Error::Mesh { reason, .. } if reason.contains("fixture_parts")),
        "{err:?}"
    );
    // A description inside its package finds package:// meshes above its own folder.
    let text = one_link(
        "<geometry><mesh filename=\"package://fixture_parts/meshes/octahedron.obj\"/></geometry>",
    );
    let inside = fixture("packages/fixture_parts/meshes");
    let model = RobotModel::from_urdf_str(&text, &inside, &UrdfOptions::default()).unwrap();
    assert_eq!(model.links[1].shapes.len(), 1);
}

#[test]
fn bad_joint_positions_name_the_field() {
    let model = fixture_chain();
    let mut data = KinematicsData::new(&model);
    let err = model
        .forward_kinematics(&[0.0, 0.0], &mut data)
        .unwrap_err();
    assert_eq!(
        err,
        Error::WrongLength {
            field: "q".into(),
            expected: 3,
            got: 2
        }
    );
    let err = model
        .forward_kinematics(&[0.0, f64::NAN, 0.0], &mut data)
        .unwrap_err();
    assert_eq!(err.field().unwrap(), "q[1]");
    let err = model
        .forward_kinematics(&[0.0, 0.0, f64::INFINITY], &mut data)
        .unwrap_err();
    assert_eq!(err.field().unwrap(), "q[2]");
}

#[test]
fn bad_obstacles_name_the_field() {
    let cases = [
        (
            ObstacleShape::Sphere { radius: -0.1 },
            "obstacles[1].sphere.radius",
        ),
        (
            ObstacleShape::Box {
                half_extents: Vector3::new(0.1, -0.2, 0.1),
            },
            "obstacles[1].box.half_extents.y",
        ),
        (
            ObstacleShape::Capsule {
                half_length: -0.1,
                radius: 0.1,
            },
            "obstacles[1].capsule.half_length",
        ),
        (
            ObstacleShape::Cylinder {
                half_length: 0.1,
                radius: f64::NAN,
            },
            "obstacles[1].cylinder.radius",
        ),
    ];
    let model = fixture_chain();
    let mut data = KinematicsData::new(&model);
    model.forward_kinematics(&[0.0; 3], &mut data).unwrap();
    for (shape, field) in cases {
        let obstacles = [
            Obstacle::sphere(Point3::new(1.0, 0.0, 0.0), 0.1),
            Obstacle {
                shape,
                pose: Isometry3::identity(),
                velocity: Vector3::zeros(),
            },
        ];
        assert_eq!(
            obstacles[1].validate(1).unwrap_err().field().unwrap(),
            field
        );
        let mut out = Vec::new();
        let err =
            link_obstacle_proximity_checked(&model, &data, &obstacles, 0.2, &mut out).unwrap_err();
        assert_eq!(err.field().unwrap(), field);
    }
    let mut out = Vec::new();
    let err = link_obstacle_proximity_checked(&model, &data, &[], -1.0, &mut out).unwrap_err();
    assert_eq!(err.field().unwrap(), "influence_distance");
    let flat = [
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(1.0, 0.0, 0.0),
        Point3::new(0.0, 1.0, 0.0),
        Point3::new(1.0, 1.0, 0.0),
    ];
    let err = ObstacleShape::convex_hull("obstacles[0].convex.points", &flat).unwrap_err();
    assert_eq!(err.field().unwrap(), "obstacles[0].convex.points");
    let mut nan = flat;
    nan[2].y = f64::NAN;
    let err = ObstacleShape::convex_hull("obstacles[0].convex.points", &nan).unwrap_err();
    assert_eq!(err.field().unwrap(), "obstacles[0].convex.points[2][1]");
}

/// A revolute or prismatic joint keeps the range its description gives, as `JointKind::Revolute`
/// defines it: `lower = upper = 0` (URDF's defaults for an absent `lower` and `upper`) holds the
/// joint at 0 rather than freeing it; without any `<limit>` (which URDF requires for both types)
/// the joint is refused.
#[test]
fn revolute_and_prismatic_joints_keep_the_range_given() {
    let sphere = "<geometry><sphere radius=\"0.1\"/></geometry>";
    for kind in ["revolute", "prismatic"] {
        let held = one_link(sphere).replace(
            "type=\"continuous\"",
            &format!("type=\"{kind}\"><limit velocity=\"1.5\" effort=\"1\"/"),
        );
        let limits = load(&held).unwrap().joints[0].limits;
        assert_eq!(
            (limits.lower, limits.upper, limits.velocity),
            (0.0, 0.0, 1.5),
            "{kind}"
        );
        let without_limit =
            one_link(sphere).replace("type=\"continuous\"", &format!("type=\"{kind}\""));
        let err = load_err(&without_limit);
        assert!(
            matches!(err, Error::UrdfInvalid { .. })
                && err
                    .to_string()
                    .contains(&format!("joint 'j': a {kind} joint needs a <limit>")),
            "{err:?}"
        );
    }
    // A continuous joint needs none and has no position limits.
    let limits = load(&one_link(sphere)).unwrap().joints[0].limits;
    assert_eq!(
        (limits.lower, limits.upper),
        (f64::NEG_INFINITY, f64::INFINITY)
    );
}

/// Obstacle sizes that overflow the proximity query (a capsule half length of 1e308 used to
/// come back as `point[0]: must be finite, got NaN`) are refused naming the size, with the bound
/// and the value written short.
#[test]
fn overflowing_obstacle_sizes_are_refused_naming_the_size() {
    use linkavoid::obstacle::MAX_OBSTACLE_SIZE;
    let cases = [
        (
            ObstacleShape::Capsule {
                half_length: 1e308,
                radius: 0.1,
            },
            "obstacles[0].capsule.half_length",
        ),
        (
            ObstacleShape::Sphere { radius: 2e6 },
            "obstacles[0].sphere.radius",
        ),
        (
            ObstacleShape::Box {
                half_extents: Vector3::new(0.1, 0.1, 1e200),
            },
            "obstacles[0].box.half_extents.z",
        ),
        (
            ObstacleShape::Cylinder {
                half_length: 1e7,
                radius: 0.1,
            },
            "obstacles[0].cylinder.half_length",
        ),
    ];
    for (shape, field) in cases {
        let obstacle = Obstacle {
            shape,
            pose: Isometry3::identity(),
            velocity: Vector3::zeros(),
        };
        let err = obstacle.validate(0).unwrap_err();
        assert_eq!(err.field().unwrap(), field);
        let message = err.to_string();
        assert!(
            message.contains(&format!(
                "must be at most {}",
                linkavoid::error::short(MAX_OBSTACLE_SIZE)
            )) && message.len() < 90,
            "{message}"
        );
    }
    let far = [
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(1.0, 0.0, 0.0),
        Point3::new(0.0, 1.0, 0.0),
        Point3::new(0.0, 0.0, 1e300),
    ];
    let err = ObstacleShape::convex_hull("obstacles[0].convex.points", &far).unwrap_err();
    assert_eq!(err.field().unwrap(), "obstacles[0].convex.points[3][2]");
    assert!(err.to_string().len() < 90, "{err}");
    // Numbers in messages are short: no 309-digit 1e308.
    assert_eq!(linkavoid::error::short(1e308), "1e308");
    assert_eq!(linkavoid::error::short(-0.25), "-0.25");
    assert_eq!(linkavoid::error::short(1e6), "1000000");
    assert_eq!(linkavoid::error::short(0.1 + 0.2), "0.30000000000000004");
    assert_eq!(linkavoid::error::short(-2.5e-300), "-2.5e-300");
}
