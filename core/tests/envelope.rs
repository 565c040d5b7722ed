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

/// A capsule's surface by two parameters: `s` along a meridian from the bottom pole (arc
/// length, `0..=pi r + L`) and the angle `phi` about the axis.
struct CapsuleSurface {
    pose: nalgebra::Isometry3<f64>,
    a: Point3<f64>,
    b: Point3<f64>,
    radius: f64,
    x: Vector3<f64>,
    y: Vector3<f64>,
    z: Vector3<f64>,
    length: f64,
}

impl CapsuleSurface {
    fn new(shape: &linkavoid::CollisionShape) -> Self {
        let capsule = shape
            .shape
            .as_capsule()
            .expect("the iiwa14 envelope is made of capsules");
        let (a, b) = (capsule.segment.a, capsule.segment.b);
        let length = (b - a).norm();
        let z = (b - a) / length;
        let x = z
            .cross(&Vector3::x())
            .try_normalize(1e-9)
            .unwrap_or_else(|| z.cross(&Vector3::y()).normalize());
        Self {
            pose: shape.pose,
            a,
            b,
            radius: capsule.radius,
            y: z.cross(&x),
            x,
            z,
            length,
        }
    }

    fn meridian(&self) -> f64 {
        std::f64::consts::PI * self.radius + self.length
    }

    /// The surface point at `(s, phi)`, in the link frame.
    fn point(&self, s: f64, phi: f64) -> Point3<f64> {
        let r = self.radius;
        let quarter = std::f64::consts::FRAC_PI_2 * r;
        let s = s.clamp(0.0, self.meridian());
        let radial = self.x * phi.cos() + self.y * phi.sin();
        let local = if s < quarter {
            let theta = s / r;
            self.a + (radial * theta.sin() - self.z * theta.cos()) * r
        } else if s < quarter + self.length {
            self.a + self.z * (s - quarter) + radial * r
        } else {
            let theta = (s - quarter - self.length) / r;
            self.b + (radial * theta.cos() + self.z * theta.sin()) * r
        };
        self.pose * local
    }
}

/// The largest distance from the envelope's surface to `hull_distance`'s object: a grid of
/// about `spacing` over each capsule, then a pattern search from the best grid points down to
/// 0.1 mm steps (the maximum is sharp, at the capsules' ends, so a grid alone misses it).
fn largest_gap(
    model: &RobotModel,
    link: usize,
    hull_distance: &dyn Fn(&Point3<f64>) -> f64,
) -> f64 {
    let spacing = 0.012;
    let mut best = 0.0f64;
    for shape in &model.links[link].shapes {
        let surface = CapsuleSurface::new(shape);
        let steps_s = (surface.meridian() / spacing).ceil() as usize;
        let steps_phi =
            ((2.0 * std::f64::consts::PI * surface.radius / spacing).ceil() as usize).max(8);
        let (ds, dphi) = (
            surface.meridian() / steps_s as f64,
            2.0 * std::f64::consts::PI / steps_phi as f64,
        );
        let gap = |s: f64, phi: f64| hull_distance(&surface.point(s, phi));
        let mut grid: Vec<(f64, f64, f64)> = (0..=steps_s)
            .flat_map(|i| (0..steps_phi).map(move |k| (i as f64 * ds, k as f64 * dphi)))
            .map(|(s, phi)| (gap(s, phi), s, phi))
            .collect();
        grid.sort_by(|p, q| q.0.total_cmp(&p.0));
        for &(start, mut s, mut phi) in grid.iter().take(8) {
            let (mut value, mut step) = (start, 1.0);
            while step * ds > 1e-4 {
                let moves = [
                    (1.0, 0.0),
                    (-1.0, 0.0),
                    (0.0, 1.0),
                    (0.0, -1.0),
                    (1.0, 1.0),
                    (1.0, -1.0),
                    (-1.0, 1.0),
                    (-1.0, -1.0),
                ];
                let candidate = moves
                    .iter()
                    .map(|(u, v)| {
                        let (s2, phi2) = (
                            (s + u * step * ds).clamp(0.0, surface.meridian()),
                            phi + v * step * dphi,
                        );
                        (gap(s2, phi2), s2, phi2)
                    })
                    .max_by(|p, q| p.0.total_cmp(&q.0))
                    .expect("eight moves");
                if candidate.0 > value {
                    (value, s, phi) = candidate;
                } else {
                    step /= 2.0;
                }
            }
            best = best.max(value);
        }
    }
    best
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
        // How much larger the envelope is than the link: its surface against the mesh hull.
        let gap = largest_gap(&ours, index, &|p| {
            their_link
                .shapes
                .iter()
                .map(|s| s.shape.distance_to_point(&s.pose, p, true))
                .fold(f64::INFINITY, f64::min)
        });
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
            // Both are searched maxima, to a fraction of a millimetre.
            assert!(
                (gap * 1e3 - noted_gap).abs() <= 0.5,
                "{}: max gap {:.1} mm, NOTES.md says {noted_gap}",
                link.name,
                gap * 1e3
            );
        }
    }
}
