//! Our iiwa14's collision capsules enclose PyBullet's iiwa: every vertex of every link mesh of
//! `pybullet_data/kuka_iiwa` (the collision STLs, as our own loader reads PyBullet's
//! `model.urdf` into convex hulls with its collision origins and scale, and the visual OBJs)
//! lies inside our `urdf/iiwa14.urdf` shape of the same link. The two models' link frames are
//! checked to coincide first, so the comparison can be made link by link in link frames.
//!
//! Per link the test prints (`--nocapture`) the clearance (the smallest distance from a mesh
//! vertex to the envelope's surface) and the gap (the largest distance from a point of the
//! envelope's surface to the mesh hull, sampled), and checks them against the table in
//! `urdf/NOTES.md`, made independently by `tools/fit_iiwa_envelope.py`.

mod common;

use common::{iiwa14, pybullet_data, workspace, Rng};
use linkavoid::mesh::read_vertices;
use linkavoid::{KinematicsData, RobotModel, UrdfOptions};
use nalgebra::{Point3, Vector3};

/// Signed distance from `point` (link frame) to the link's envelope: negative inside.
fn signed_distance(model: &RobotModel, link: usize, point: &Point3<f64>) -> f64 {
    model.links[link]
        .shapes
        .iter()
        .map(|s| {
            let projection = s.shape.project_point(&s.pose, point, false);
            let d = (projection.point - point).norm();
            if projection.is_inside {
                -d
            } else {
                d
            }
        })
        .fold(f64::INFINITY, f64::min)
}

/// Points on the surface of a capsule shape of `model`'s link, about `spacing` apart.
fn capsule_surface(model: &RobotModel, link: usize, spacing: f64) -> Vec<Point3<f64>> {
    let mut points = Vec::new();
    for shape in &model.links[link].shapes {
        let capsule = shape
            .shape
            .as_capsule()
            .expect("the iiwa14 envelope is made of capsules");
        let (a, b, r) = (capsule.segment.a, capsule.segment.b, capsule.radius);
        let axis = b - a;
        let length = axis.norm();
        let z = axis / length;
        let x = z
            .cross(&Vector3::x())
            .try_normalize(1e-9)
            .unwrap_or_else(|| z.cross(&Vector3::y()).normalize());
        let y = z.cross(&x);
        let around = ((2.0 * std::f64::consts::PI * r / spacing).ceil() as usize).max(8);
        let along = ((length / spacing).ceil() as usize).max(1);
        let caps = ((std::f64::consts::FRAC_PI_2 * r / spacing).ceil() as usize).max(2);
        for k in 0..around {
            let phi = 2.0 * std::f64::consts::PI * k as f64 / around as f64;
            let radial = x * phi.cos() + y * phi.sin();
            for i in 0..=along {
                points.push(a + axis * (i as f64 / along as f64) + radial * r);
            }
            for i in 1..=caps {
                let theta = std::f64::consts::FRAC_PI_2 * i as f64 / caps as f64;
                let out = radial * theta.cos() * r;
                points.push(b + out + z * theta.sin() * r);
                points.push(a + out - z * theta.sin() * r);
            }
        }
        for p in &mut points {
            *p = shape.pose * *p;
        }
    }
    points
}

/// `link -> (clearance mm, max gap mm)` from the table in `urdf/NOTES.md`.
fn notes_table() -> std::collections::HashMap<String, (f64, f64)> {
    let notes = std::fs::read_to_string(workspace().join("urdf/NOTES.md")).unwrap_or_default();
    notes
        .lines()
        .filter_map(|line| {
            let cells: Vec<&str> = line.split('|').map(str::trim).collect();
            if cells.len() < 5 || !cells[1].starts_with("iiwa_link_") {
                return None;
            }
            Some((
                cells[1].to_string(),
                (cells[3].parse().ok()?, cells[4].parse().ok()?),
            ))
        })
        .collect()
}

#[test]
fn iiwa14_capsules_enclose_pybullet_meshes() {
    let ours = iiwa14();
    let data_dir = pybullet_data();
    let theirs = RobotModel::from_urdf_file(
        data_dir.join("kuka_iiwa/model.urdf"),
        &UrdfOptions::default(),
    )
    .expect("PyBullet's kuka_iiwa/model.urdf loads with our loader");
    assert_eq!(ours.links.len(), theirs.links.len());

    // The same q gives the same body frames, so link frames can be compared one to one.
    let (mut ours_data, mut theirs_data) =
        (KinematicsData::new(&ours), KinematicsData::new(&theirs));
    let mut rng = Rng::new(5);
    for _ in 0..50 {
        let q = rng.configuration(&ours);
        ours.forward_kinematics(&q, &mut ours_data).unwrap();
        theirs.forward_kinematics(&q, &mut theirs_data).unwrap();
        for (a, b) in ours_data.link_poses.iter().zip(&theirs_data.link_poses) {
            // PyBullet's model writes pi/2 with 11 decimals: agreement to 1e-10, not 1e-15.
            assert!((a.to_homogeneous() - b.to_homogeneous()).abs().max() < 1e-10);
        }
    }

    let notes = notes_table();
    println!("link          vertices  clearance (mm)  max gap (mm)   NOTES.md clearance, gap (mm)");
    for (index, (link, their_link)) in ours.links.iter().zip(&theirs.links).enumerate() {
        // The collision meshes, as our loader turned them into hulls in the body frame.
        let mut vertices: Vec<Point3<f64>> = their_link
            .shapes
            .iter()
            .flat_map(|s| {
                let hull = s.shape.as_convex_polyhedron().expect("meshes become hulls");
                hull.points().iter().map(|p| s.pose * p).collect::<Vec<_>>()
            })
            .collect();
        assert!(!vertices.is_empty(), "{}: no mesh hull", their_link.name);
        // Every raw vertex of both meshes (identity origins and no scale in the model), so the
        // check does not rest on the hull alone.
        for file in [format!("link_{index}.stl"), format!("link_{index}.obj")] {
            let raw = read_vertices(&data_dir.join("kuka_iiwa/meshes").join(&file)).unwrap();
            vertices.extend(raw);
        }
        let worst = vertices
            .iter()
            .map(|v| signed_distance(&ours, index, v))
            .fold(f64::NEG_INFINITY, f64::max);
        let clearance = -worst;
        // How much larger the envelope is than the link: surface points against the hull.
        let gap = capsule_surface(&ours, index, 0.004)
            .iter()
            .map(|p| {
                their_link
                    .shapes
                    .iter()
                    .map(|s| s.shape.distance_to_point(&s.pose, p, true))
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max);
        let noted = notes.get(&link.name);
        println!(
            "{:<13} {:>8}  {:>14.2}  {:>12.1}   {}",
            link.name,
            vertices.len(),
            clearance * 1e3,
            gap * 1e3,
            noted.map_or("-".to_string(), |(c, g)| format!("{c:.1}, {g:.1}"))
        );
        assert!(
            worst < 0.0,
            "{}: a PyBullet mesh vertex lies {:.2} mm outside our envelope",
            link.name,
            worst * 1e3
        );
        if let Some(&(noted_clearance, noted_gap)) = noted {
            assert!(
                (clearance * 1e3 - noted_clearance).abs() <= 0.1,
                "{}: clearance {:.2} mm, NOTES.md says {noted_clearance}",
                link.name,
                clearance * 1e3
            );
            // The gap is a maximum over samples (ours every 4 mm, theirs every 2 mm).
            assert!(
                (gap * 1e3 - noted_gap).abs() <= 3.0,
                "{}: max gap {:.1} mm, NOTES.md says {noted_gap}",
                link.name,
                gap * 1e3
            );
        }
    }
}
