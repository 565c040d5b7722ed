//! A mesh made of several convex pieces becomes one hull per piece, so the envelope follows the
//! link: measured against PyBullet's collision shapes of the kuka_iiwa (STL) and the xarm6 (OBJ
//! of V-HACD pieces) at points around every link (`tests/reference/mesh_gap.json`, made by
//! `tools/measure_mesh_gap.py`).
//!
//! Symptom: every mesh was one convex hull of all its vertices, which reads the xarm6's links
//! up to 9.9 cm closer than PyBullet's shapes (safe, but it blocks motion). Fix: OBJ objects and
//! groups, and STL connected components, each become a hull. The test prints, per link, the
//! gap (PyBullet's distance minus ours, so positive where ours reads too close) before (one
//! hull) and after (one hull per piece), and checks that no link got worse and that the pieces
//! never read farther than PyBullet's shapes beyond PyBullet's margin.

mod common;

use common::{reference, reference_urdf};
use linkavoid::{KinematicsData, RobotModel, UrdfOptions};
use nalgebra::Point3;
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::ConvexPolyhedron;

/// How much farther than PyBullet's shapes ours may read, m: PyBullet's convex hulls carry a
/// collision margin, and it reports distances of its hull computed in single precision.
const PYBULLET_MARGIN: f64 = 1.5e-3;

fn vector(value: &serde_json::Value) -> Vec<f64> {
    value
        .as_array()
        .expect("an array")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect()
}

#[test]
fn mesh_pieces_follow_pybullet_collision_shapes() {
    let reference = reference("mesh_gap.json");
    println!(
        "robot      link              pieces  points  max gap before (mm)  after (mm)  min gap after (mm)"
    );
    let mut improved = 0;
    for (robot, entry) in reference.as_object().expect("robots") {
        let options = UrdfOptions {
            base_link: entry["base_link"].as_str().map(str::to_string),
            tip_link: entry["tip_link"].as_str().map(str::to_string),
            ..UrdfOptions::default()
        };
        let urdf = reference_urdf(entry["urdf"].as_str().expect("urdf"));
        let model = RobotModel::from_urdf_file(&urdf, &options).unwrap();
        let mut data = KinematicsData::new(&model);
        model
            .forward_kinematics(&vec![0.0; model.dof()], &mut data)
            .unwrap();
        for (name, link) in entry["links"].as_object().expect("links") {
            let (index, _) = model.description_link(name).unwrap();
            let world_m_body = data.link_poses[index];
            let shapes: Vec<_> = model.links[index]
                .shapes
                .iter()
                .filter(|s| &s.source_link == name)
                .collect();
            assert!(!shapes.is_empty(), "{robot} {name}: no shapes");
            // The hull the loader used to build: of every vertex of the link's mesh.
            let all: Vec<Point3<f64>> = shapes
                .iter()
                .flat_map(|s| {
                    let hull = s.shape.as_convex_polyhedron().expect("meshes become hulls");
                    hull.points().iter().map(|p| s.pose * p).collect::<Vec<_>>()
                })
                .collect();
            let single = ConvexPolyhedron::from_convex_hull(&all).expect("a hull");
            let points = link["points"].as_array().expect("points");
            let distances = vector(&link["distances"]);
            let (mut before, mut after, mut lowest) =
                (f64::NEG_INFINITY, f64::NEG_INFINITY, f64::INFINITY);
            for (point, &theirs) in points.iter().zip(&distances) {
                let x = vector(point);
                let x = Point3::new(x[0], x[1], x[2]);
                let pieces = shapes
                    .iter()
                    .map(|s| {
                        s.shape
                            .distance_to_point(&(world_m_body * s.pose), &x, true)
                    })
                    .fold(f64::INFINITY, f64::min);
                let whole = single.distance_to_point(&world_m_body, &x, true);
                before = before.max(theirs - whole);
                after = after.max(theirs - pieces);
                lowest = lowest.min(theirs - pieces);
                // The pieces lie inside the single hull: they never read closer than it.
                assert!(
                    pieces >= whole - 1e-12,
                    "{robot} {name}: {pieces} < {whole}"
                );
            }
            println!(
                "{robot:<10} {name:<17} {:>6}  {:>6}  {:>19.1}  {:>10.1}  {:>18.1}",
                shapes.len(),
                points.len(),
                before * 1e3,
                after * 1e3,
                lowest * 1e3
            );
            assert!(
                lowest > -PYBULLET_MARGIN,
                "{robot} {name}: reads {:.2} mm farther than PyBullet's shapes",
                -lowest * 1e3
            );
            improved += usize::from(after < before - 1e-3);
        }
    }
    assert!(
        improved >= 4,
        "only {improved} links improved by 1 mm or more"
    );
}
