//! Link–obstacle proximity: against closed-form answers (sphere–sphere, sphere–capsule, box
//! faces, edges and corners, cylinder sides and caps, a convex hull's face), the closed-form
//! sphere fast path against parry's generic query on the whole iiwa14, the bounding-sphere
//! culling against a brute-force search, and PyBullet's `getClosestPoints` on primitive shapes
//! (`tests/reference/proximity_primitives.json`, made by `tools/make_reference.py`).

mod common;

use common::{iiwa14, reference, Rng};
use linkavoid::model::{BoundingSphere, EndEffector};
use linkavoid::{
    link_obstacle_proximity, CollisionShape, Joint, JointKind, JointLimits, KinematicsData, Link,
    Obstacle, ObstacleShape, Proximity, RobotModel,
};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, SharedShape};

/// A one-joint robot whose moving link carries `shapes` (poses in the link frame, which is the
/// world frame at `q = 0`).
fn model_with(shapes: Vec<(SharedShape, Isometry3<f64>)>) -> RobotModel {
    let body = |name: &str| Link {
        name: name.into(),
        merged_links: vec![name.into()],
        merged_link_frames: vec![Isometry3::identity()],
        shapes: vec![],
        bounding_sphere: None,
    };
    let mut arm = body("arm");
    // A deliberately loose bounding sphere: culling is tested on the real models below.
    arm.bounding_sphere = Some(BoundingSphere {
        center: Point3::origin(),
        radius: 10.0,
    });
    arm.shapes = shapes
        .into_iter()
        .map(|(shape, pose)| CollisionShape::new(shape, pose, "arm"))
        .collect();
    RobotModel {
        name: "probe".into(),
        joints: vec![Joint {
            name: "j".into(),
            kind: JointKind::Continuous,
            origin: Isometry3::identity(),
            axis: Vector3::z_axis(),
            limits: JointLimits {
                lower: f64::NEG_INFINITY,
                upper: f64::INFINITY,
                velocity: 1.0,
            },
        }],
        links: vec![body("base"), arm],
        end_effector: EndEffector {
            name: "arm".into(),
            link: 1,
            offset: Isometry3::identity(),
        },
    }
}

/// The one proximity between the probe's link and `obstacle` (influence distance 10 m).
fn probe(shapes: Vec<(SharedShape, Isometry3<f64>)>, obstacle: Obstacle) -> Proximity {
    let model = model_with(shapes);
    let mut data = KinematicsData::new(&model);
    model.forward_kinematics(&[0.0], &mut data).unwrap();
    let mut out = Vec::new();
    link_obstacle_proximity(&model, &data, &[obstacle], 10.0, &mut out);
    assert_eq!(out.len(), 1, "{out:?}");
    out[0]
}

fn obstacle(shape: ObstacleShape, pose: Isometry3<f64>) -> Obstacle {
    Obstacle {
        shape,
        pose,
        velocity: Vector3::zeros(),
    }
}

fn sphere_at(center: Point3<f64>, radius: f64) -> Vec<(SharedShape, Isometry3<f64>)> {
    vec![(
        SharedShape::ball(radius),
        Isometry3::translation(center.x, center.y, center.z),
    )]
}

#[track_caller]
fn assert_close(
    p: &Proximity,
    distance: f64,
    on_link: Point3<f64>,
    on_obstacle: Point3<f64>,
    normal: Vector3<f64>,
    tolerance: f64,
) {
    assert!(
        (p.distance - distance).abs() < tolerance,
        "distance {} expected {distance}: {p:?}",
        p.distance
    );
    assert!(
        (p.point_on_link - on_link).norm() < tolerance,
        "point on link {:?} expected {on_link:?}",
        p.point_on_link
    );
    assert!(
        (p.point_on_obstacle - on_obstacle).norm() < tolerance,
        "point on obstacle {:?} expected {on_obstacle:?}",
        p.point_on_obstacle
    );
    assert!(
        (p.normal.into_inner() - normal).norm() < tolerance,
        "normal {:?} expected {normal:?}",
        p.normal
    );
    assert!((p.normal.norm() - 1.0).abs() < 1e-12);
}

/// Every answer must satisfy the definitions whatever the case: a unit normal, and when apart
/// the normal is the direction from the obstacle's point to the link's and the distance their
/// separation.
#[track_caller]
fn assert_consistent(p: &Proximity, tolerance: f64) {
    assert!((p.normal.norm() - 1.0).abs() < 1e-9);
    assert!(p.distance.is_finite());
    let gap = p.point_on_link - p.point_on_obstacle;
    if p.distance > tolerance {
        assert!((gap.norm() - p.distance).abs() < tolerance, "{p:?}");
        assert!(
            (gap / gap.norm() - p.normal.into_inner()).norm() < tolerance.sqrt(),
            "{p:?}"
        );
    }
}

#[test]
fn sphere_sphere_closed_form() {
    let center = Point3::new(0.3, -0.1, 0.2);
    let direction = Vector3::new(1.0, 2.0, -2.0) / 3.0;
    for (separation, expected) in [(0.5, 0.2), (0.3, 0.0), (0.2, -0.1), (0.0, -0.3)] {
        let obstacle_center = center + direction * separation;
        let p = probe(
            sphere_at(center, 0.1),
            Obstacle::sphere(obstacle_center, 0.2),
        );
        assert!((p.distance - expected).abs() < 1e-12, "{separation}: {p:?}");
        if separation > 0.0 {
            assert_close(
                &p,
                expected,
                center + direction * 0.1,
                obstacle_center - direction * 0.2,
                -direction,
                1e-12,
            );
        }
        assert_consistent(&p, 1e-9);
    }
}

#[test]
fn sphere_capsule_closed_form_both_ways() {
    // A capsule along the world direction `axis`, half length 0.2, radius 0.05.
    let axis = UnitQuaternion::from_euler_angles(0.3, -0.4, 0.5) * Vector3::z();
    let center = Point3::new(0.1, 0.2, 0.3);
    let pose = Isometry3::from_parts(
        Translation3::from(center.coords),
        UnitQuaternion::rotation_between(&Vector3::z(), &axis).unwrap(),
    );
    let side = axis.cross(&Vector3::x()).normalize();
    // (sphere centre, expected distance, expected closest point on the axis)
    let cases = [
        (
            center + axis * 0.1 + side * 0.4,
            0.4 - 0.05 - 0.1,
            center + axis * 0.1,
        ),
        (center + axis * 0.5, 0.3 - 0.05 - 0.1, center + axis * 0.2),
        (
            center - axis * 0.3 + side * 0.1,
            (0.1f64.hypot(0.1)) - 0.05 - 0.1,
            center - axis * 0.2,
        ),
        (center + side * 0.12, 0.12 - 0.05 - 0.1, center),
        (
            center + axis * 0.05 + side * 0.02,
            0.02 - 0.05 - 0.1,
            center + axis * 0.05,
        ),
    ];
    for (sphere, expected, on_axis) in cases {
        let normal = (on_axis - sphere).normalize();
        // The link is the capsule (fast path), the obstacle the sphere.
        let p = probe(
            vec![(SharedShape::capsule_z(0.2, 0.05), pose)],
            Obstacle::sphere(sphere, 0.1),
        );
        assert_close(
            &p,
            expected,
            on_axis - normal * 0.05,
            sphere + normal * 0.1,
            normal,
            1e-12,
        );
        // The link is the sphere, the obstacle the capsule (parry's generic query).
        let q = probe(
            sphere_at(sphere, 0.1),
            obstacle(
                ObstacleShape::Capsule {
                    half_length: 0.2,
                    radius: 0.05,
                },
                pose,
            ),
        );
        assert_close(
            &q,
            expected,
            sphere + normal * 0.1,
            on_axis - normal * 0.05,
            -normal,
            1e-9,
        );
    }
}

#[test]
fn box_faces_edges_corners_closed_form_both_ways() {
    let half = Vector3::new(0.3, 0.2, 0.1);
    let pose = Isometry3::new(Vector3::new(0.5, -0.2, 0.4), Vector3::new(0.2, 0.7, -0.3));
    let r = 0.05;
    // In the box frame: (sphere centre, expected distance, closest box point, outward normal)
    let cases = [
        // faces
        (
            Vector3::new(0.4, 0.05, 0.02),
            0.1 - r,
            Vector3::new(0.3, 0.05, 0.02),
            Vector3::x(),
        ),
        (
            Vector3::new(-0.1, -0.35, 0.0),
            0.15 - r,
            Vector3::new(-0.1, -0.2, 0.0),
            -Vector3::y(),
        ),
        (
            Vector3::new(0.0, 0.1, 0.3),
            0.2 - r,
            Vector3::new(0.0, 0.1, 0.1),
            Vector3::z(),
        ),
        // edges
        (
            Vector3::new(0.36, 0.28, 0.0),
            0.1 - r,
            Vector3::new(0.3, 0.2, 0.0),
            Vector3::new(0.6, 0.8, 0.0),
        ),
        (
            Vector3::new(0.0, -0.26, -0.18),
            0.1 - r,
            Vector3::new(0.0, -0.2, -0.1),
            Vector3::new(0.0, -0.6, -0.8),
        ),
        // corners
        (
            Vector3::new(0.32, 0.24, 0.14),
            (0.02f64.powi(2) + 0.04f64.powi(2) + 0.04f64.powi(2)).sqrt() - r,
            half,
            Vector3::new(1.0, 2.0, 2.0) / 3.0,
        ),
        (
            Vector3::new(-0.32, -0.24, 0.14),
            0.06 - r,
            Vector3::new(-0.3, -0.2, 0.1),
            Vector3::new(-1.0, -2.0, 2.0) / 3.0,
        ),
        // touching a face, and penetrating it (centre inside, nearest face +x)
        (
            Vector3::new(0.35, 0.0, 0.0),
            0.0,
            Vector3::new(0.3, 0.0, 0.0),
            Vector3::x(),
        ),
        (
            Vector3::new(0.28, 0.0, 0.01),
            -0.02 - r,
            Vector3::new(0.3, 0.0, 0.01),
            Vector3::x(),
        ),
    ];
    for (local, expected, on_box, outward) in cases {
        let centre = pose * Point3::from(local);
        let on_box = pose * Point3::from(on_box);
        let outward = pose.rotation * outward.normalize();
        // The link is the sphere, the obstacle the box.
        let p = probe(
            sphere_at(centre, r),
            obstacle(ObstacleShape::Box { half_extents: half }, pose),
        );
        assert_close(&p, expected, centre - outward * r, on_box, outward, 1e-9);
        // The link is the box, the obstacle the sphere: the normal turns round.
        let q = probe(
            vec![(SharedShape::cuboid(half.x, half.y, half.z), pose)],
            Obstacle::sphere(centre, r),
        );
        assert_close(&q, expected, on_box, centre - outward * r, -outward, 1e-9);
    }
}

#[test]
fn capsule_link_against_box_and_cylinder() {
    // A capsule along world x (half length 0.2, radius 0.05), centred above a box's top face
    // (z = 0.1) and a cylinder's cap (z = 0.3); the segment core takes parry's query.
    let along_x = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
    let capsule_at = |z: f64| {
        vec![(
            SharedShape::capsule_z(0.2, 0.05),
            Isometry3::from_parts(Translation3::new(0.05, 0.02, z), along_x),
        )]
    };
    let cuboid = ObstacleShape::Box {
        half_extents: Vector3::new(0.3, 0.2, 0.1),
    };
    let cylinder = ObstacleShape::Cylinder {
        half_length: 0.3,
        radius: 0.5,
    };
    for (shape, top) in [(cuboid, 0.1), (cylinder, 0.3)] {
        for height in [0.3, 0.05, 0.0, -0.03] {
            let z = top + 0.05 + height;
            let p = probe(
                capsule_at(z),
                obstacle(shape.clone(), Isometry3::identity()),
            );
            assert!(
                (p.distance - height).abs() < 1e-9,
                "{} at {height}: {p:?}",
                shape.kind()
            );
            assert!(
                (p.normal.into_inner() - Vector3::z()).norm() < 1e-9,
                "{p:?}"
            );
            assert!((p.point_on_link.z - (z - 0.05)).abs() < 1e-9, "{p:?}");
            assert!((p.point_on_obstacle.z - top).abs() < 1e-9, "{p:?}");
            assert!((p.point_on_link.x - 0.05).abs() <= 0.2 + 1e-9);
            assert_consistent(&p, 1e-9);
        }
    }
}

#[test]
fn cylinder_obstacle_stands_along_z() {
    let pose = Isometry3::new(Vector3::new(0.2, 0.1, 0.0), Vector3::new(0.0, 0.0, 0.4));
    let cylinder = ObstacleShape::Cylinder {
        half_length: 0.3,
        radius: 0.1,
    };
    let side = pose * Point3::new(0.25, 0.0, 0.2);
    let p = probe(sphere_at(side, 0.05), obstacle(cylinder.clone(), pose));
    assert_close(
        &p,
        0.1,
        side - pose.rotation * Vector3::x() * 0.05,
        pose * Point3::new(0.1, 0.0, 0.2),
        pose.rotation * Vector3::x(),
        1e-9,
    );
    let above = pose * Point3::new(0.05, 0.0, 0.45);
    let p = probe(sphere_at(above, 0.05), obstacle(cylinder, pose));
    assert_close(
        &p,
        0.1,
        above - Vector3::z() * 0.05,
        pose * Point3::new(0.05, 0.0, 0.3),
        Vector3::z(),
        1e-9,
    );
}

#[test]
fn convex_hull_obstacle_face() {
    // The tetrahedron (0,0,0), (1,0,0), (0,1,0), (0,0,1): its slanted face has normal
    // (1,1,1)/sqrt(3) at distance 1/sqrt(3) from the origin.
    let points = [
        Point3::origin(),
        Point3::new(1.0, 0.0, 0.0),
        Point3::new(0.0, 1.0, 0.0),
        Point3::new(0.0, 0.0, 1.0),
    ];
    let hull = ObstacleShape::convex_hull("obstacles[0].convex.points", &points).unwrap();
    let n = Vector3::new(1.0, 1.0, 1.0) / 3f64.sqrt();
    let on_face = Point3::new(1.0, 1.0, 1.0) / 3.0;
    let centre = on_face + n * 0.3;
    let p = probe(
        sphere_at(centre, 0.1),
        obstacle(hull, Isometry3::identity()),
    );
    assert_close(&p, 0.2, centre - n * 0.1, on_face, n, 1e-9);
}

#[test]
fn a_link_of_several_shapes_reports_its_closest() {
    // A ball at x = 0, a box at x = 0.5 (top face z = 0.1), a capsule at x = 1 (top cap centre
    // z = 0.1, radius 0.05); a sphere of radius 0.1 passes 0.4 m above each in turn.
    let shapes = vec![
        (SharedShape::ball(0.1), Isometry3::identity()),
        (
            SharedShape::cuboid(0.1, 0.1, 0.1),
            Isometry3::translation(0.5, 0.0, 0.0),
        ),
        (
            SharedShape::capsule_z(0.1, 0.05),
            Isometry3::translation(1.0, 0.0, 0.0),
        ),
    ];
    for (x, expected, on_link) in [(0.0, 0.2, 0.1), (0.5, 0.2, 0.1), (1.0, 0.15, 0.15)] {
        let p = probe(
            shapes.clone(),
            Obstacle::sphere(Point3::new(x, 0.0, 0.4), 0.1),
        );
        assert_close(
            &p,
            expected,
            Point3::new(x, 0.0, on_link),
            Point3::new(x, 0.0, 0.3),
            -Vector3::z(),
            1e-9,
        );
    }
}

/// Seeded sphere obstacles around the arm's reach.
fn spheres_near(rng: &mut Rng, count: usize) -> Vec<Obstacle> {
    (0..count)
        .map(|_| {
            Obstacle::sphere(
                Point3::new(
                    rng.uniform(-0.8, 0.8),
                    rng.uniform(-0.8, 0.8),
                    rng.uniform(0.0, 1.3),
                ),
                rng.uniform(0.02, 0.15),
            )
        })
        .collect()
}

/// A closest pair as parry gives it: distance, point on the link, on the obstacle, normal.
type Closest = (f64, Point3<f64>, Point3<f64>, Vector3<f64>);

/// parry's exact ball query (projection of the centre) on every shape of `link`, the closest
/// winning: what the fast path must reproduce.
fn parry_ball_query(
    model: &RobotModel,
    data: &KinematicsData,
    link: usize,
    sphere: &Obstacle,
) -> Option<Closest> {
    let ObstacleShape::Sphere { radius } = sphere.shape else {
        unreachable!()
    };
    model.links[link]
        .shapes
        .iter()
        .filter_map(|shape| {
            query::contact(
                &(data.link_poses[link] * shape.pose),
                shape.shape.as_ref(),
                &sphere.pose,
                &Ball::new(radius),
                100.0,
            )
            .unwrap()
            .map(|c| (c.dist, c.point1, c.point2, -c.normal1.into_inner()))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

#[test]
fn sphere_fast_path_agrees_with_parry_on_iiwa14() {
    let model = iiwa14();
    let mut rng = Rng::new(31);
    let mut data = KinematicsData::new(&model);
    let (mut fast, mut generic) = (Vec::new(), Vec::new());
    let (mut compared, mut penetrating) = (0, 0);
    let (mut worst_exact, mut worst_capsule) = (0.0f64, 0.0f64);
    for _ in 0..300 {
        let q = rng.configuration(&model);
        model.forward_kinematics(&q, &mut data).unwrap();
        let spheres = spheres_near(&mut rng, 8);
        // A capsule of zero length is the same sphere.
        let capsules: Vec<Obstacle> = spheres
            .iter()
            .map(|s| {
                let ObstacleShape::Sphere { radius } = s.shape else {
                    unreachable!()
                };
                obstacle(
                    ObstacleShape::Capsule {
                        half_length: 0.0,
                        radius,
                    },
                    s.pose,
                )
            })
            .collect();
        link_obstacle_proximity(&model, &data, &spheres, 0.3, &mut fast);
        link_obstacle_proximity(&model, &data, &capsules, 0.3, &mut generic);
        for a in &fast {
            // Against parry's exact ball query: agreement to rounding.
            let (distance, point1, point2, normal) =
                parry_ball_query(&model, &data, a.link, &spheres[a.obstacle]).unwrap();
            let error = (a.distance - distance)
                .abs()
                .max((a.point_on_link - point1).norm())
                .max((a.point_on_obstacle - point2).norm())
                .max((a.normal.into_inner() - normal).norm());
            worst_exact = worst_exact.max(error);
            assert!(
                error < 1e-9,
                "{a:?}: parry {distance} {point1:?} {point2:?} {normal:?}"
            );
            assert_consistent(a, 1e-9);
            compared += 1;
            penetrating += usize::from(a.distance < 0.0);
        }
        // The zero-length capsule goes through the capsule core: the same answers.
        assert_eq!(fast.len(), generic.len(), "q = {q:?}");
        for (a, b) in fast.iter().zip(&generic) {
            assert_eq!((a.link, a.obstacle), (b.link, b.obstacle));
            let error = (a.distance - b.distance)
                .abs()
                .max((a.point_on_link - b.point_on_link).norm())
                .max((a.normal.into_inner() - b.normal.into_inner()).norm());
            worst_capsule = worst_capsule.max(error);
            assert!(error < 1e-12, "{a:?}\n{b:?}");
        }
    }
    println!("fast path: worst error against parry's ball query {worst_exact:.1e}, as a zero-length capsule {worst_capsule:.1e}");
    assert!(
        compared > 1000 && penetrating > 100,
        "compared {compared}, penetrating {penetrating}"
    );
}

#[test]
fn culling_loses_nothing_and_keeps_the_order() {
    let model = iiwa14();
    let mut rng = Rng::new(41);
    let mut data = KinematicsData::new(&model);
    let (mut culled, mut all) = (Vec::new(), Vec::new());
    let influence = 0.2;
    let (mut reported, mut reported_past_32) = (0, 0);
    for round in 0..100 {
        model
            .forward_kinematics(&rng.configuration(&model), &mut data)
            .unwrap();
        // Every other scene past 32 obstacles, the bounding spheres' chunk, with the other
        // shapes in the second.
        let mut obstacles = spheres_near(&mut rng, if round % 2 == 0 { 6 } else { 36 });
        let pose = Isometry3::new(
            Vector3::new(
                rng.uniform(-0.6, 0.6),
                rng.uniform(-0.6, 0.6),
                rng.uniform(0.0, 1.2),
            ),
            Vector3::new(
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
            ),
        );
        obstacles.push(obstacle(
            ObstacleShape::Box {
                half_extents: Vector3::new(0.1, 0.2, 0.05),
            },
            pose,
        ));
        obstacles.push(obstacle(
            ObstacleShape::Cylinder {
                half_length: 0.2,
                radius: 0.05,
            },
            pose,
        ));
        obstacles.push(obstacle(
            ObstacleShape::Capsule {
                half_length: 0.15,
                radius: 0.03,
            },
            pose.inverse(),
        ));
        // A hull whose points lie away from its frame's origin.
        let corner = Vector3::new(0.2, -0.1, 0.3);
        let points: Vec<Point3<f64>> = [
            [0.0, 0.0, 0.0],
            [0.2, 0.0, 0.0],
            [0.0, 0.15, 0.0],
            [0.0, 0.0, 0.1],
            [0.1, 0.1, 0.1],
        ]
        .iter()
        .map(|p| Point3::from(Vector3::from(*p) + corner))
        .collect();
        obstacles.push(obstacle(
            ObstacleShape::convex_hull("obstacles[9].convex.points", &points).unwrap(),
            pose,
        ));
        link_obstacle_proximity(&model, &data, &obstacles, influence, &mut culled);
        link_obstacle_proximity(&model, &data, &obstacles, 100.0, &mut all);
        assert_eq!(
            all.len(),
            model.links.iter().filter(|l| !l.shapes.is_empty()).count() * obstacles.len()
        );
        let expected: Vec<Proximity> = all
            .iter()
            .copied()
            .filter(|p| p.distance < influence)
            .collect();
        assert_eq!(culled, expected);
        assert!(culled
            .windows(2)
            .all(|w| (w[0].link, w[0].obstacle) < (w[1].link, w[1].obstacle)));
        reported += culled.len();
        reported_past_32 += culled.iter().filter(|p| p.obstacle >= 32).count();
    }
    assert!(
        reported > 50 && reported_past_32 > 20,
        "{reported}, past 32: {reported_past_32}"
    );
    // Far obstacles are never reported.
    link_obstacle_proximity(
        &model,
        &data,
        &[Obstacle::sphere(Point3::new(5.0, 0.0, 0.0), 0.1)],
        influence,
        &mut culled,
    );
    assert!(culled.is_empty());
}

fn vector(value: &serde_json::Value) -> Vector3<f64> {
    let v: Vec<f64> = value
        .as_array()
        .expect("an array")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect();
    Vector3::new(v[0], v[1], v[2])
}

fn json_pose(shape: &serde_json::Value) -> Isometry3<f64> {
    let p = vector(&shape["position"]);
    let q: Vec<f64> = shape["quaternion_xyzw"]
        .as_array()
        .expect("quaternion")
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    Isometry3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2])),
    )
}

fn json_obstacle(shape: &serde_json::Value) -> ObstacleShape {
    let f = |key: &str| {
        shape[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} in {shape}"))
    };
    match shape["kind"].as_str().expect("kind") {
        "sphere" => ObstacleShape::Sphere {
            radius: f("radius"),
        },
        "capsule" => ObstacleShape::Capsule {
            half_length: f("half_length"),
            radius: f("radius"),
        },
        "cylinder" => ObstacleShape::Cylinder {
            half_length: f("half_length"),
            radius: f("radius"),
        },
        "box" => ObstacleShape::Box {
            half_extents: vector(&shape["half_extents"]),
        },
        other => panic!("unknown kind {other}"),
    }
}

/// The link shape of a reference pair: the same primitive as a URDF would give (capsules and
/// cylinders along local z).
fn json_link_shape(shape: &serde_json::Value) -> (SharedShape, Isometry3<f64>) {
    let pose = json_pose(shape);
    match json_obstacle(shape) {
        ObstacleShape::Sphere { radius } => (SharedShape::ball(radius), pose),
        ObstacleShape::Capsule {
            half_length,
            radius,
        } => (SharedShape::capsule_z(half_length, radius), pose),
        ObstacleShape::Cylinder {
            half_length,
            radius,
        } => (
            SharedShape::cylinder(half_length, radius),
            pose * Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2),
        ),
        ObstacleShape::Box { half_extents } => (
            SharedShape::cuboid(half_extents.x, half_extents.y, half_extents.z),
            pose,
        ),
        ObstacleShape::ConvexHull(_) => unreachable!(),
    }
}

#[test]
fn primitives_match_pybullet_closest_points() {
    let reference = reference("proximity_primitives.json");
    let pairs = reference["pairs"].as_array().expect("pairs");
    assert!(pairs.len() >= 20, "only {} pairs", pairs.len());
    let (mut worst_distance, mut worst_point, mut worst_normal) = (0.0f64, 0.0f64, 0.0f64);
    let mut kinds = std::collections::BTreeSet::new();
    for (i, pair) in pairs.iter().enumerate() {
        let (shape1, shape2) = (&pair["shape1"], &pair["shape2"]);
        kinds.insert((
            shape1["kind"].as_str().unwrap().to_string(),
            shape2["kind"].as_str().unwrap().to_string(),
        ));
        let p = probe(
            vec![json_link_shape(shape1)],
            obstacle(json_obstacle(shape2), json_pose(shape2)),
        );
        let distance = pair["distance"].as_f64().unwrap();
        let normal = vector(&pair["normal_2_to_1"]);
        let point1 = Point3::from(vector(&pair["point1"]));
        let point2 = Point3::from(vector(&pair["point2"]));
        // Sphere, capsule and box pairs are answered in closed form on both sides; the file
        // states the tolerance its maker holds them to.
        let tolerance = reference["tolerance"].as_f64().unwrap_or(1e-9);
        let error_distance = (p.distance - distance).abs();
        let error_point = (p.point_on_link - point1)
            .norm()
            .max((p.point_on_obstacle - point2).norm());
        let error_normal = (p.normal.into_inner() - normal).norm();
        assert!(
            error_distance < tolerance && error_point < 10.0 * tolerance && error_normal < 10.0 * tolerance,
            "pair {i} ({} vs {}): ours {p:?}, PyBullet distance {distance} point1 {point1:?} point2 \
             {point2:?} normal {normal:?}",
            shape1["kind"], shape2["kind"]
        );
        worst_distance = worst_distance.max(error_distance);
        worst_point = worst_point.max(error_point);
        worst_normal = worst_normal.max(error_normal);
    }
    println!(
        "{} pairs over {kinds:?}: worst distance error {worst_distance:.2e}, point {worst_point:.2e}, \
         normal {worst_normal:.2e}",
        pairs.len()
    );
}

/// The signed distance from `point` to a box of `half_extents` at `pose`, and its gradient (the
/// outward normal), by hand: outside, the distance to the clamped point; inside, minus the
/// distance to the nearest face.
fn point_box(
    point: Point3<f64>,
    half_extents: Vector3<f64>,
    pose: &Isometry3<f64>,
) -> (f64, Vector3<f64>) {
    let local = pose.inverse_transform_point(&point).coords;
    let clamped = local.zip_map(&half_extents, |v, h| v.clamp(-h, h));
    let outside = local - clamped;
    if outside.norm() > 0.0 {
        return (outside.norm(), pose.rotation * outside.normalize());
    }
    let (axis, room) = (0..3)
        .map(|i| (i, half_extents[i] - local[i].abs()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    let mut normal = Vector3::zeros();
    normal[axis] = local[axis].signum();
    (-room, pose.rotation * normal)
}

#[test]
fn corners_of_polyhedral_links_near_an_obstacle_are_reported_exactly() {
    use linkavoid::proximity::{corner_proximities, CORNERS_PER_SHAPE};
    let mut rng = Rng::new(17);
    let band = 0.04;
    let mut reported = 0;
    for case in 0..300 {
        // A tilted box and a tetrahedron hull on the link, a rotated box obstacle nearby.
        let link_box = Isometry3::from_parts(
            Translation3::new(rng.uniform(-0.05, 0.05), 0.0, 0.0),
            UnitQuaternion::from_euler_angles(rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 0.0),
        );
        let hull_points = [
            Point3::new(0.2, 0.0, 0.0),
            Point3::new(0.3, 0.0, 0.0),
            Point3::new(0.2, 0.1, 0.0),
            Point3::new(0.2, 0.0, 0.1),
        ];
        let shapes = vec![
            (SharedShape::cuboid(0.1, 0.05, 0.02), link_box),
            (
                SharedShape::convex_hull(&hull_points).unwrap(),
                Isometry3::identity(),
            ),
        ];
        let half_extents = Vector3::new(0.3, 0.3, 0.05);
        let pose = Isometry3::from_parts(
            Translation3::new(0.1, 0.0, -0.05 - rng.uniform(-0.01, 0.05)),
            UnitQuaternion::from_euler_angles(rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), 0.0),
        );
        let model = model_with(shapes);
        let mut data = KinematicsData::new(&model);
        model.forward_kinematics(&[0.0], &mut data).unwrap();
        let obstacles = [obstacle(ObstacleShape::Box { half_extents }, pose)];
        let mut pairs = Vec::new();
        link_obstacle_proximity(&model, &data, &obstacles, 10.0, &mut pairs);
        let mut corners = Vec::new();
        corner_proximities(&model, &data, &obstacles, &pairs, band, &mut corners);
        // Every corner of both shapes, by hand; per shape the nearest few within the band
        // must be reported, and nothing else.
        let mut box_corners = Vec::new();
        for i in 0..8 {
            let sign = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
            box_corners.push(link_box * Point3::new(sign(1) * 0.1, sign(2) * 0.05, sign(4) * 0.02));
        }
        let mut found = 0;
        for shape_corners in [box_corners, hull_points.to_vec()] {
            let mut expected: Vec<(f64, Vector3<f64>, Point3<f64>)> = shape_corners
                .into_iter()
                .filter(|c| (pairs[0].point_on_link - c).norm() > 1e-12)
                .map(|c| {
                    let (distance, normal) = point_box(c, half_extents, &pose);
                    (distance, normal, c)
                })
                .filter(|e| e.0 < band)
                .collect();
            expected.sort_by(|a, b| a.0.total_cmp(&b.0));
            expected.truncate(CORNERS_PER_SHAPE);
            for (distance, normal, corner) in expected {
                let c = corners
                    .iter()
                    .find(|c| (c.point_on_link - corner).norm() < 1e-12)
                    .unwrap_or_else(|| {
                        panic!("case {case}: corner {corner:?} at {distance} missing")
                    });
                found += 1;
                assert!(
                    (c.distance - distance).abs() < 1e-12,
                    "case {case}: {c:?} vs {distance}"
                );
                assert!(
                    (c.normal.into_inner() - normal).norm() < 1e-9,
                    "case {case}: {c:?} vs {normal:?}"
                );
                assert!(
                    c.distance >= pairs[0].distance - 1e-12,
                    "case {case}: closer than the pair"
                );
                assert_eq!((c.link, c.obstacle), (1, 0));
            }
        }
        assert_eq!(
            found,
            corners.len(),
            "case {case}: a point that is no nearest corner"
        );
        reported += found;
    }
    assert!(
        reported > 300,
        "too few corners near the obstacle to test: {reported}"
    );
}

/// On arms whose links are several convex hulls (PyBullet's xarm6 and panda, as shipped), the
/// per-link and per-shape culling loses nothing: every (link, obstacle) pair within the
/// influence distance is reported with the distance of its nearest shape, against a brute
/// force that queries every shape of every link with parry's own distance.
#[test]
fn culling_loses_nothing_on_links_of_several_hulls() {
    use linkavoid::UrdfOptions;
    use parry3d_f64::shape::{Capsule, ConvexPolyhedron, Cuboid, Shape};
    let load = |file: &str, tip: Option<&str>| {
        RobotModel::from_urdf_file(
            common::pybullet_data().join(file),
            &UrdfOptions {
                tip_link: tip.map(String::from),
                ..UrdfOptions::default()
            },
        )
        .unwrap()
    };
    let influence = 0.2;
    let mut rng = Rng::new(43);
    let mut compared = 0;
    for model in [
        load("xarm/xarm6_robot.urdf", None),
        load("franka_panda/panda.urdf", Some("panda_hand")),
    ] {
        let mut data = KinematicsData::new(&model);
        for _ in 0..60 {
            model
                .forward_kinematics(&rng.configuration(&model), &mut data)
                .unwrap();
            let mut obstacles = Vec::new();
            let mut parry_shapes: Vec<Box<dyn Shape>> = Vec::new();
            for k in 0..8 {
                let link = 1 + k % (model.links.len() - 1);
                let origin = data.link_poses[link].translation.vector;
                let pose = Isometry3::new(
                    origin
                        + Vector3::new(
                            rng.uniform(-0.3, 0.3),
                            rng.uniform(-0.3, 0.3),
                            rng.uniform(-0.3, 0.3),
                        ),
                    Vector3::new(
                        rng.uniform(-2.0, 2.0),
                        rng.uniform(-2.0, 2.0),
                        rng.uniform(-2.0, 2.0),
                    ),
                );
                let (shape, parry): (ObstacleShape, Box<dyn Shape>) = match k % 4 {
                    0 | 1 => {
                        // Long boards as well as small boxes.
                        let h = Vector3::new(
                            rng.uniform(0.01, 0.6),
                            rng.uniform(0.01, 0.3),
                            rng.uniform(0.01, 0.05),
                        );
                        (
                            ObstacleShape::Box { half_extents: h },
                            Box::new(Cuboid::new(h)),
                        )
                    }
                    2 => {
                        let (half_length, radius) = (rng.uniform(0.0, 0.3), rng.uniform(0.01, 0.1));
                        (
                            ObstacleShape::Capsule {
                                half_length,
                                radius,
                            },
                            // Its segment (the radius taken off below): parry's GJK on a
                            // rounded shape stops ~1e-5 short of the distance.
                            Box::new(Capsule::new_z(half_length, 0.0)),
                        )
                    }
                    _ => {
                        let points: Vec<Point3<f64>> = (0..12)
                            .map(|_| {
                                Point3::new(
                                    rng.uniform(-0.1, 0.1),
                                    rng.uniform(-0.1, 0.1),
                                    rng.uniform(-0.1, 0.1),
                                )
                            })
                            .collect();
                        (
                            ObstacleShape::convex_hull("hull", &points).unwrap(),
                            Box::new(ConvexPolyhedron::from_convex_hull(&points).unwrap()),
                        )
                    }
                };
                obstacles.push(obstacle(shape, pose));
                parry_shapes.push(parry);
            }
            let mut found = Vec::new();
            link_obstacle_proximity(&model, &data, &obstacles, influence, &mut found);
            for (l, link) in model.links.iter().enumerate() {
                if link.shapes.is_empty() {
                    continue;
                }
                for (o, obstacle) in obstacles.iter().enumerate() {
                    let nearest = link
                        .shapes
                        .iter()
                        .map(|s| {
                            query::distance(
                                &(data.link_poses[l] * s.pose),
                                s.shape.as_ref(),
                                &obstacle.pose,
                                parry_shapes[o].as_ref(),
                            )
                            .unwrap()
                        })
                        .fold(f64::INFINITY, f64::min)
                        - match obstacle.shape {
                            ObstacleShape::Capsule { radius, .. } => radius,
                            _ => 0.0,
                        };
                    let reported = found.iter().find(|p| p.link == l && p.obstacle == o);
                    if nearest > 1e-6 && (nearest - influence).abs() > 1e-6 {
                        assert_eq!(
                            reported.is_some(),
                            nearest < influence,
                            "link {l} obstacle {o}: nearest {nearest}, reported {reported:?}"
                        );
                        if let Some(p) = reported {
                            assert!(
                                (p.distance - nearest).abs() < 1e-9,
                                "link {l} obstacle {o}: {} vs {nearest}",
                                p.distance
                            );
                            compared += 1;
                        }
                    } else if nearest <= 1e-6 {
                        // Touching or penetrating (parry's distance is 0 then).
                        assert!(reported.is_some_and(|p| p.distance <= 1e-6));
                    }
                }
            }
        }
    }
    assert!(compared > 500, "too few pairs within reach: {compared}");
}
