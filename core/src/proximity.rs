//! Link–obstacle proximity: the closest pair of points between each link and each obstacle
//! within the influence distance.
//!
//! Spheres and capsules, on either side, are treated as a core (a point or a segment) swept by
//! a radius. Two of them get a closed form (segment–segment distance, no dispatch): the fast
//! path for the common case of sphere obstacles against an arm of capsules and spheres. A
//! capsule apart from a box gets one too (segment–box distance, exact where GJK stops at its
//! tolerance). Every other pair goes to parry's contact query, on the cores where there are
//! any. The tests hold the closed forms against parry (its exact ball query, and GJK) and both
//! against PyBullet.

use nalgebra::{Isometry3, Point3, Unit, Vector3};
use parry3d_f64::query;
use parry3d_f64::shape::{ConvexPolyhedron, Cuboid, Segment, Shape, TypedShape};

use crate::error::{ensure_non_negative, Result};
use crate::kinematics::KinematicsData;
use crate::model::RobotModel;
use crate::obstacle::{Obstacle, ObstacleShape};

/// The closest pair between one link and one obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proximity {
    /// Link index in the model.
    pub link: usize,
    /// Obstacle index in the list given.
    pub obstacle: usize,
    /// Signed distance in m; negative when penetrating.
    pub distance: f64,
    /// `x0`: the closest point on the link, world frame.
    pub point_on_link: Point3<f64>,
    /// `x_obs`: the closest point on the obstacle, world frame.
    pub point_on_obstacle: Point3<f64>,
    /// `n`: unit normal from the obstacle towards the link, world frame (defined also when
    /// touching or penetrating).
    pub normal: Unit<Vector3<f64>>,
}

/// One narrow-phase answer, before it is tagged with its link and obstacle.
#[derive(Debug, Clone, Copy)]
struct Pair {
    distance: f64,
    point_on_link: Point3<f64>,
    point_on_obstacle: Point3<f64>,
    normal: Unit<Vector3<f64>>,
}

/// Finds, for every (link, obstacle) pair closer than `influence_distance`, its closest pair of
/// points, and writes them into `out` (cleared first), ordered by link then obstacle.
///
/// # Behavior
/// A bounding-sphere test culls far pairs before the exact query, so far obstacles cost little.
/// Nothing is allocated once `out` has grown to its working size, except by parry's
/// penetration solver (EPA) for a penetrating pair that has a box, cylinder or hull in it. For a link of several
/// shapes the closest shape wins. Touching and penetrating pairs are reported with a distance
/// of zero or less, witness points on each surface (when penetrating, `point_on_link` lies
/// inside the obstacle and `point_on_obstacle` inside the link) and a normal that points the
/// way the link must move to get out: away from the obstacle when apart, `n = (x0 - x_obs) /
/// |x0 - x_obs|`, and along the shortest way out when penetrating. Where that way is not
/// unique (a sphere obstacle centred on a capsule's axis), a fixed perpendicular is chosen.
/// Links without collision shapes are never reported.
///
/// # Arguments
/// * `data` — from [`RobotModel::forward_kinematics`] at the configuration of interest.
/// * `obstacles` — validated obstacles ([`Obstacle::validate`]).
/// * `influence_distance` — in m, finite and non-negative; pairs at or beyond it are left out.
///   [`link_obstacle_proximity_checked`] checks both.
///
/// # Example
/// ```
/// # use linkavoid::*;
/// # use nalgebra::Point3;
/// let urdf = r#"<robot name="r">
///   <link name="base"/>
///   <link name="arm"><collision><geometry><sphere radius="0.1"/></geometry></collision></link>
///   <joint name="j" type="continuous"><parent link="base"/><child link="arm"/>
///     <axis xyz="0 0 1"/></joint>
/// </robot>"#;
/// let model = RobotModel::from_urdf_str(urdf, std::path::Path::new("."), &UrdfOptions::default())?;
/// let mut data = KinematicsData::new(&model);
/// model.forward_kinematics(&[0.0], &mut data)?;
/// let obstacles = [Obstacle::sphere(Point3::new(0.5, 0.0, 0.0), 0.2)];
/// let mut found = Vec::new();
/// link_obstacle_proximity(&model, &data, &obstacles, 0.3, &mut found);
/// assert_eq!(found.len(), 1);
/// assert!((found[0].distance - 0.2).abs() < 1e-12);
/// assert!((found[0].normal.x + 1.0).abs() < 1e-12); // from the obstacle towards the link
/// # Ok::<(), linkavoid::Error>(())
/// ```
pub fn link_obstacle_proximity(
    model: &RobotModel,
    data: &KinematicsData,
    obstacles: &[Obstacle],
    influence_distance: f64,
    out: &mut Vec<Proximity>,
) {
    out.clear();
    // No pair to find, and no chunk of spheres to lay out.
    if obstacles.is_empty() {
        return;
    }
    // The world pose, rounded core and bounding sphere of the link's first shapes, once per
    // link rather than once per obstacle, when the first obstacle gets past the bounding
    // spheres (a link of more shapes makes the rest per obstacle).
    let mut hoisted: [Option<Hoisted>; HOISTED_SHAPES] = [None; HOISTED_SHAPES];
    // The bounding spheres of the first obstacles once per call rather than once per link (a
    // cylinder's radius is a `hypot`, a hull's sphere a pass over its points); a later chunk's
    // per link.
    let first_chunk = ObstacleSpheres::new(obstacles, influence_distance);
    for (link_index, link) in model.links.iter().enumerate() {
        let (Some(bound), Some(link_pose)) =
            (link.bounding_sphere, data.link_poses.get(link_index))
        else {
            continue;
        };
        let link_center = link_pose * bound.center;
        let several_shapes = link.shapes.len() > 1;
        let mut hoisted_ready = false;
        for (chunk_index, chunk) in obstacles.chunks(SPHERE_CHUNK).enumerate() {
            let later_chunk;
            let spheres = if chunk_index == 0 {
                &first_chunk
            } else {
                later_chunk = ObstacleSpheres::new(chunk, influence_distance);
                &later_chunk
            };
            let mut near = spheres.near(&link_center, bound.radius);
            while near != 0 {
                let index_in_chunk = near.trailing_zeros() as usize;
                near &= near - 1;
                let obstacle_index = chunk_index * SPHERE_CHUNK + index_in_chunk;
                let obstacle = &chunk[index_in_chunk];
                // A long box's bounding sphere is a poor bound: the exact distance of the link's
                // centre is cheap for the primitives (and for a sphere the test above is it).
                if !matches!(obstacle.shape, ObstacleShape::Sphere { .. })
                    && point_distance(obstacle, &link_center)
                        .is_some_and(|d| d - bound.radius >= influence_distance)
                {
                    continue;
                }
                if !hoisted_ready {
                    for (slot, shape) in hoisted.iter_mut().zip(&link.shapes) {
                        Hoisted::fill(slot, shape, link_pose, several_shapes);
                    }
                    hoisted_ready = true;
                }
                let mut best: Option<Pair> = None;
                for (s, shape) in link.shapes.iter().enumerate() {
                    // By reference, its core too: the copy of a hoisted shape costs as much as
                    // its use.
                    let mut unhoisted = None;
                    let Hoisted {
                        pose: shape_pose,
                        core,
                        center,
                        radius,
                    } = match hoisted.get(s) {
                        Some(Some(slot)) => slot,
                        _ => Hoisted::fill(&mut unhoisted, shape, link_pose, several_shapes),
                    };
                    // A shape whose bounding sphere is clear of the obstacle by more than the
                    // influence distance or the best pair so far cannot be nearer (skipped only
                    // when clear: a penetration's depth is not bounded this way).
                    if several_shapes {
                        if let Some(clear) = point_distance(obstacle, center).map(|d| d - radius) {
                            if clear > 0.0
                                && (clear >= influence_distance
                                    || best.is_some_and(|b| clear >= b.distance))
                            {
                                continue;
                            }
                        }
                    }
                    let pair = narrow_phase_with_core(
                        shape.shape.as_ref(),
                        shape_pose,
                        core.as_ref(),
                        obstacle,
                        influence_distance,
                    );
                    let Some(pair) = pair else {
                        continue;
                    };
                    if pair.distance < influence_distance
                        && best.is_none_or(|b| pair.distance < b.distance)
                    {
                        best = Some(pair);
                    }
                }
                if let Some(pair) = best {
                    out.push(Proximity {
                        link: link_index,
                        obstacle: obstacle_index,
                        distance: pair.distance,
                        point_on_link: pair.point_on_link,
                        point_on_obstacle: pair.point_on_obstacle,
                        normal: pair.normal,
                    });
                }
            }
        }
    }
}

/// A sphere enclosing the obstacle, world frame: in closed form for the primitives (each is
/// centred on its frame's origin), from the points for a hull.
fn bounding_sphere(obstacle: &Obstacle) -> (Point3<f64>, f64) {
    match (&obstacle.shape, primitive_bounding_radius(&obstacle.shape)) {
        (ObstacleShape::ConvexHull(hull), _) => {
            let sphere = hull.compute_bounding_sphere(&obstacle.pose);
            (*sphere.center(), sphere.radius())
        }
        (_, radius) => (
            Point3::from(obstacle.pose.translation.vector),
            radius.unwrap_or(0.0),
        ),
    }
}

/// The bounding spheres of a chunk of at most [`SPHERE_CHUNK`] obstacles, coordinate by
/// coordinate, so that one link's test against the chunk runs in vector lanes.
struct ObstacleSpheres {
    x: [f64; SPHERE_CHUNK],
    y: [f64; SPHERE_CHUNK],
    z: [f64; SPHERE_CHUNK],
    /// The influence distance plus the sphere's radius: what the link's radius adds to.
    reach: [f64; SPHERE_CHUNK],
    /// Bit `i` set for each obstacle of the chunk.
    present: u32,
}

impl ObstacleSpheres {
    /// The spheres of the first [`SPHERE_CHUNK`] of `obstacles`.
    fn new(obstacles: &[Obstacle], influence_distance: f64) -> Self {
        let mut spheres = Self {
            x: [0.0; SPHERE_CHUNK],
            y: [0.0; SPHERE_CHUNK],
            z: [0.0; SPHERE_CHUNK],
            reach: [0.0; SPHERE_CHUNK],
            present: 0,
        };
        for (i, obstacle) in obstacles.iter().take(SPHERE_CHUNK).enumerate() {
            let (center, radius) = bounding_sphere(obstacle);
            spheres.x[i] = center.x;
            spheres.y[i] = center.y;
            spheres.z[i] = center.z;
            spheres.reach[i] = influence_distance + radius;
            spheres.present |= 1 << i;
        }
        spheres
    }

    /// Bit `i` set for each obstacle of the chunk whose sphere may be within the influence
    /// distance of the link's (`center`, `radius`): the spheres' gap `|c2 - c1| - r1 - r2`
    /// against the influence distance, squared (no root for the far pairs, which are most of
    /// them).
    fn near(&self, center: &Point3<f64>, radius: f64) -> u32 {
        let mut far = 0u32;
        // Blocks of four lanes (the arrays' length is a multiple of four), up to the last
        // obstacle: straight-line code the compiler turns into vector instructions.
        let blocks = ((u32::BITS - self.present.leading_zeros()) as usize).div_ceil(4);
        for block in 0..blocks {
            // The four lanes' squared gaps and reaches first, then their comparisons as bits.
            let (mut gap, mut reach) = ([0.0; 4], [0.0; 4]);
            for lane in 0..4 {
                let i = 4 * block + lane;
                let (dx, dy, dz) = (
                    self.x[i] - center.x,
                    self.y[i] - center.y,
                    self.z[i] - center.z,
                );
                gap[lane] = dx * dx + dy * dy + dz * dz;
                let r = self.reach[i] + radius;
                reach[lane] = r * r;
            }
            let block_far = (0..4).fold(0, |bits, lane| {
                bits | u32::from(gap[lane] >= reach[lane]) << lane
            });
            far |= block_far << (4 * block);
        }
        self.present & !far
    }
}

/// The radius of the smallest sphere about its frame's origin that encloses a primitive
/// (`None` for a hull, whose sphere is centred elsewhere).
fn primitive_bounding_radius(shape: &ObstacleShape) -> Option<f64> {
    match shape {
        ObstacleShape::Sphere { radius } => Some(*radius),
        ObstacleShape::Box { half_extents } => Some(half_extents.norm()),
        ObstacleShape::Capsule {
            half_length,
            radius,
        } => Some(half_length + radius),
        ObstacleShape::Cylinder {
            half_length,
            radius,
        } => Some(half_length.hypot(*radius)),
        ObstacleShape::ConvexHull(_) => None,
    }
}

/// [`link_obstacle_proximity`] after checking its inputs.
///
/// # Errors
/// [`crate::Error::InvalidInput`] naming `influence_distance` when it is negative or not
/// finite, or the first bad field of an obstacle (`obstacles[i]...`, see
/// [`Obstacle::validate`]); `out` is then left as it was.
pub fn link_obstacle_proximity_checked(
    model: &RobotModel,
    data: &KinematicsData,
    obstacles: &[Obstacle],
    influence_distance: f64,
    out: &mut Vec<Proximity>,
) -> Result<()> {
    ensure_non_negative("influence_distance", influence_distance)?;
    for (index, obstacle) in obstacles.iter().enumerate() {
        obstacle.validate(index)?;
    }
    link_obstacle_proximity(model, data, obstacles, influence_distance, out);
    Ok(())
}

/// The corners of the polyhedral shapes (convex hulls and boxes) of every link that has a pair
/// in `pairs` closer than `band`, each as a [`Proximity`] to that pair's obstacle: per shape
/// the [`CORNERS_PER_SHAPE`] nearest corners closer than `band`, nearest first, then up to
/// [`EDGES_PER_SHAPE`] points of its edges (the edge rows: each edge's closest point to the
/// obstacle, outside it and inside the edge), into `out` (cleared first), in the order of
/// `pairs`.
///
/// # Behavior
/// A pair's closest points stand for the whole pair only to first order: between two flat
/// faces that are nearly parallel, a small rotation brings another corner of the link closer
/// than the witness, so a bound on the witness's approach leaves the rest of the face free to
/// approach. Every corner is a point of the link's surface, so holding each corner back is a
/// restriction the link must meet anyway (`docs/step.md`, section 8); spheres and capsules
/// have no corners (their distance is smooth). The distance of a corner is signed (negative
/// inside the obstacle), its normal points from its projection on the obstacle's surface
/// towards it (outwards when inside), and where the corner lies on the surface, the pair's own
/// normal stands in. A corner that is the pair's own witness point is left out.
pub fn corner_proximities(
    model: &RobotModel,
    data: &KinematicsData,
    obstacles: &[Obstacle],
    pairs: &[Proximity],
    band: f64,
    out: &mut Vec<Proximity>,
) {
    out.clear();
    for pair in pairs.iter().filter(|p| p.distance < band) {
        let (Some(link), Some(link_pose)) =
            (model.links.get(pair.link), data.link_poses.get(pair.link))
        else {
            continue;
        };
        let obstacle = &obstacles[pair.obstacle];
        for shape in &link.shapes {
            // Spheres, capsules and cylinders have neither corners nor edges.
            let Some(polyhedron) = Polyhedron::of(shape.shape.as_ref()) else {
                continue;
            };
            let obstacle_pose = obstacle.shape_pose();
            let shape_pose = link_pose * shape.pose;
            let sphere = shape.bounding_sphere;
            if point_distance(obstacle, &(shape_pose * sphere.center))
                .is_some_and(|d| d - sphere.radius >= band)
            {
                continue; // no corner of it can be within the band
            }
            // The nearest few corners of this shape, nearest first.
            let mut nearest: [Option<Proximity>; CORNERS_PER_SHAPE] = [None; CORNERS_PER_SHAPE];
            let mut corner = |local: Point3<f64>| {
                let point = shape_pose * local;
                if (point - pair.point_on_link).norm() <= DEGENERATE {
                    return;
                }
                let projection = obstacle
                    .shape
                    .with_shape(|s| s.project_point(&obstacle_pose, &point, false));
                let offset = point - projection.point;
                let gap = offset.norm();
                let sign = if projection.is_inside { -1.0 } else { 1.0 };
                let distance = sign * gap;
                let worst = nearest[CORNERS_PER_SHAPE - 1].map_or(band, |c| c.distance.min(band));
                if distance >= worst {
                    return;
                }
                let normal = if gap > DEGENERATE {
                    Unit::new_unchecked(offset * (sign / gap))
                } else {
                    pair.normal
                };
                let mut candidate = Some(Proximity {
                    link: pair.link,
                    obstacle: pair.obstacle,
                    distance,
                    point_on_link: point,
                    point_on_obstacle: projection.point,
                    normal,
                });
                // Insertion into the short sorted list.
                for slot in nearest.iter_mut() {
                    if slot.is_none_or(|c| candidate.is_some_and(|n| n.distance < c.distance)) {
                        std::mem::swap(slot, &mut candidate);
                    }
                }
            };
            match polyhedron {
                Polyhedron::Hull(hull) => hull.points().iter().copied().for_each(&mut corner),
                Polyhedron::Cuboid(cuboid) => {
                    let h = cuboid.half_extents;
                    for i in 0..8 {
                        let sign = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
                        corner(Point3::new(sign(1) * h.x, sign(2) * h.y, sign(4) * h.z));
                    }
                }
            }
            out.extend(nearest.iter().flatten());
            edge_proximities(polyhedron, &shape_pose, obstacle, pair, band, out);
        }
    }
}

/// The edge rows of one polyhedral link shape against `pair`'s obstacle (`docs/step.md`,
/// section 8), into `out`: for every edge of the solid (between two faces that are not
/// coplanar: a diagonal of a flat face is no edge of it, and depends on the triangulation)
/// whose closest point to the obstacle lies inside the edge (an end is a corner), closer than
/// `band` and outside the obstacle (above 0), that point; of those the [`EDGE_CANDIDATES`] nearest
/// at least [`EDGE_SPREAD`] from the pair's witness, then, nearest first, each at least
/// [`EDGE_SPREAD`] from those taken, up to [`EDGES_PER_SHAPE`] (`docs/step.md` says why none
/// inside).
///
/// Why: a face of the link along an edge or face of the box touches it along a segment whose
/// ends lie on the link's edges, with no vertex near. A turn of the link about an axis across
/// that segment swings one end in and the other out: the pair's witness is one end, its damper
/// holds, and the other end has no row of its own.
fn edge_proximities(
    shape: Polyhedron,
    shape_pose: &Isometry3<f64>,
    obstacle: &Obstacle,
    pair: &Proximity,
    band: f64,
    out: &mut Vec<Proximity>,
) {
    // Each vertex in the world frame with its distance to the obstacle (0 for a hull obstacle,
    // whose point distance is a GJK run), once per vertex rather than once per edge end.
    let vertex = |local: &Point3<f64>| {
        let world = shape_pose * local;
        Vertex {
            world,
            distance: point_distance(obstacle, &world).unwrap_or(0.0),
            away: box_gradient(obstacle, &world),
        }
    };
    let mut edges = Vec::new();
    let mut add_edge = |a: Vertex, b: Vertex| {
        let index = edges.len();
        let length = (b.world - a.world).norm();
        let bound = edge_distance_bound(a.distance, b.distance, length);
        if bound < band && !at_an_end(&a, &b, length, band) {
            edges.push(Edge {
                a: a.world,
                b: b.world,
                bound,
                index,
            });
        }
    };
    if let Polyhedron::Hull(hull) = shape {
        let vertices: Vec<_> = hull.points().iter().map(vertex).collect();
        for e in hull.edges() {
            // parry gives both triangles of a flat face's diagonal the same (merged) face.
            if e.faces.x != e.faces.y {
                add_edge(
                    vertices[e.vertices.x as usize],
                    vertices[e.vertices.y as usize],
                );
            }
        }
    } else if let Polyhedron::Cuboid(cuboid) = shape {
        let h = cuboid.half_extents;
        let vertices: [_; 8] = std::array::from_fn(|i| {
            let sign = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
            vertex(&Point3::new(sign(1) * h.x, sign(2) * h.y, sign(4) * h.z))
        });
        // The 12 edges: corners that differ in one coordinate.
        for i in 0..8 {
            for bit in [1, 2, 4] {
                if i & bit == 0 {
                    add_edge(vertices[i], vertices[i | bit]);
                }
            }
        }
    }
    // Nearest bound first, so the list below fills with near edges early and the rest are
    // skipped once their bound passes its last; the list's order is by distance, then by the
    // edge's place in the shape (the first on ties), whatever order the edges come in.
    edges.sort_unstable_by(|x, y| x.bound.total_cmp(&y.bound));
    let mut nearest: [Option<(Proximity, usize)>; EDGE_CANDIDATES] = [None; EDGE_CANDIDATES];
    for edge in &edges {
        let last = nearest[EDGE_CANDIDATES - 1];
        if last.is_some_and(|(c, _)| edge.bound > c.distance) {
            break; // this edge and every later one are farther than the list's last
        }
        let (a, b) = (edge.a, edge.b);
        // The edge as a capsule's core of radius 0: against a sphere or a capsule the closed
        // form, exact to rounding (parry's GJK between two segments stops at its tolerance,
        // 1e-10 m off here, which the soft QP's weight of 1e8 amplifies).
        let core = Rounded { a, b, radius: 0.0 };
        let Some(closest) = narrow_phase_with_core(
            &Segment::new(a, b),
            &Isometry3::identity(),
            Some(&core),
            obstacle,
            band,
        ) else {
            continue;
        };
        let point = closest.point_on_link;
        let key = (closest.distance, edge.index);
        if closest.distance >= band
            || last.is_some_and(|(c, index)| !nearer(key, (c.distance, index)))
            // Outside only; at 0 (touching, or parry's estimate for an overlap its penetration
            // solver gave up on, whose point is the obstacle's) there is nothing to hold back.
            || closest.distance <= 0.0
            || (point - a).norm() <= EDGE_END
            || (point - b).norm() <= EDGE_END
            || (point - pair.point_on_link).norm() < EDGE_SPREAD
        {
            continue;
        }
        let mut candidate = Some((
            Proximity {
                link: pair.link,
                obstacle: pair.obstacle,
                distance: closest.distance,
                point_on_link: point,
                point_on_obstacle: closest.point_on_obstacle,
                normal: closest.normal,
            },
            edge.index,
        ));
        // Insertion into the short sorted list.
        for slot in nearest.iter_mut() {
            if slot.is_none_or(|(c, index)| {
                candidate
                    .is_some_and(|(n, n_index)| nearer((n.distance, n_index), (c.distance, index)))
            }) {
                std::mem::swap(slot, &mut candidate);
            }
        }
    }
    let first = out.len();
    // By reference: moving the list into an iterator would copy it whole.
    for (candidate, _) in nearest.iter().flatten() {
        if out.len() - first == EDGES_PER_SHAPE {
            break;
        }
        let spread = out[first..]
            .iter()
            .all(|taken| (taken.point_on_link - candidate.point_on_link).norm() >= EDGE_SPREAD);
        if spread {
            out.push(*candidate);
        }
    }
}

/// A link shape that has corners and edges: a convex hull or a box.
#[derive(Clone, Copy)]
enum Polyhedron<'a> {
    Hull(&'a ConvexPolyhedron),
    Cuboid(&'a Cuboid),
}

impl<'a> Polyhedron<'a> {
    /// `None` for a shape without corners (a ball, capsule or cylinder).
    fn of(shape: &'a dyn Shape) -> Option<Self> {
        match shape.as_typed_shape() {
            TypedShape::ConvexPolyhedron(hull) => Some(Self::Hull(hull)),
            TypedShape::Cuboid(cuboid) => Some(Self::Cuboid(cuboid)),
            _ => None,
        }
    }
}

/// A vertex of a link shape: world position, distance to the obstacle (0 for a hull obstacle)
/// and, against a box, the distance's gradient there (world frame; `None` on or inside the box).
#[derive(Clone, Copy)]
struct Vertex {
    world: Point3<f64>,
    distance: f64,
    away: Option<Vector3<f64>>,
}

/// The gradient of the distance to a box obstacle at `point` (a unit vector, world frame):
/// from the box's nearest point towards `point`; `None` for another shape, or on or inside
/// the box.
fn box_gradient(obstacle: &Obstacle, point: &Point3<f64>) -> Option<Vector3<f64>> {
    let ObstacleShape::Box { half_extents } = obstacle.shape else {
        return None;
    };
    let local = obstacle.pose.inverse_transform_point(point);
    let offset = (local.coords.abs() - half_extents)
        .sup(&Vector3::zeros())
        .component_mul(&local.coords.map(f64::signum));
    let gap = offset.norm();
    (gap > DEGENERATE).then(|| obstacle.pose.rotation * (offset / gap))
}

/// Whether the edge from `a` to `b` (of `length`) is certainly nearest the obstacle at one of
/// its ends, which makes it no edge row (its closest point is a corner), so its query is
/// skipped. The distance along a line is convex: when it grows from an end into the edge at a
/// rate `s`, that end is the one nearest point. The query against a box (`segment_box_pair`)
/// takes an end exactly where the derivative there points outwards, and the lead asked of `s`
/// keeps that sign clear of rounding; should the query fall back to parry's GJK, which stops
/// within [`GJK_RELATIVE_TOLERANCE`] of the distance (below `band`), a point more than
/// [`EDGE_END`] from that end is farther by `s EDGE_END`, at least [`END_SKIP_MARGIN`] times
/// GJK's error, so GJK ends at that end too (`s` at least 0.094 at the 4 cm band of the default
/// critical distance).
fn at_an_end(a: &Vertex, b: &Vertex, length: f64, band: f64) -> bool {
    let slope = END_SKIP_MARGIN * GJK_RELATIVE_TOLERANCE * band / EDGE_END;
    let along = b.world - a.world;
    let grows = |end: &Vertex, into: Vector3<f64>| {
        end.away
            .is_some_and(|away| away.dot(&into) >= slope * length)
    };
    length > DEGENERATE && (grows(a, along) || grows(b, -along))
}

/// The relative accuracy at which parry's GJK ends (`closest_points` in parry3d-f64 0.25.3,
/// `query/gjk/gjk.rs`: the bounds on the distance within `sqrt(10 f64::EPSILON)` of it).
const GJK_RELATIVE_TOLERANCE: f64 = 4.71e-8;

/// How far beyond GJK's accuracy an end's lead must be for [`at_an_end`] to skip the query.
const END_SKIP_MARGIN: f64 = 50.0;

/// A real edge of a link shape (world frame) in the band, with a lower bound on its distance
/// and its place among the shape's edges.
struct Edge {
    a: Point3<f64>,
    b: Point3<f64>,
    bound: f64,
    index: usize,
}

/// A lower bound on the distance of an edge of `length` whose ends are `end_a` and `end_b`
/// from the obstacle: the distance is 1-Lipschitz, so a point `t` along the edge is at least
/// `end_a - t` and `end_b - (length - t)` away, and the larger of the two is least where they
/// meet, at half their sum.
fn edge_distance_bound(end_a: f64, end_b: f64, length: f64) -> f64 {
    0.5 * (end_a + end_b - length)
}

/// Whether the edge point keyed `(distance, place)` comes before the other in the edge list:
/// nearer, or as near and earlier in the shape.
fn nearer(key: (f64, usize), other: (f64, usize)) -> bool {
    key.0 < other.0 || (key.0 == other.0 && key.1 < other.1)
}

/// How many edge points of one shape are held back against one obstacle
/// (the edge rows of [`corner_proximities`]).
pub const EDGES_PER_SHAPE: usize = 4;

/// Edge points closer than this (m) to the pair's witness or to one taken already are left
/// out: they stand for the same contact, which the rows there hold already.
pub const EDGE_SPREAD: f64 = 0.01;

/// The nearest edge points of one shape among which [`EDGES_PER_SHAPE`] are taken.
pub const EDGE_CANDIDATES: usize = 16;

/// An edge's closest point within this (m) of one of its ends is that end, a corner.
const EDGE_END: f64 = 1e-6;

/// The band of [`corner_proximities`] for a critical distance `p_c`: `max(2 p_c,
/// CORNER_BAND_FLOOR)` (`docs/step.md`, section 8).
pub fn corner_band(critical_distance: f64) -> f64 {
    (2.0 * critical_distance).max(CORNER_BAND_FLOOR)
}

/// The least band within which corners are held back, in m, whatever the critical distance: a
/// corner outside the band has no row, so the band must exceed what a corner travels in a step.
/// A hand corner 0.1 m from a wrist turning at its 2.61 rad/s limit covers 2.6 mm in a 10 ms
/// step; with the band at `2 p_c` alone, `p_c = 1 mm` let the panda's hand into a box in 36
/// of the 100 clutter problems, and 3 cm let it in none (every `p_c` from 1 to 8 mm).
pub const CORNER_BAND_FLOOR: f64 = 0.03;

/// How many corners of one shape are held back against one obstacle: the nearest ones, which
/// are those that can become the closest within a step (a flat face has four).
pub const CORNERS_PER_SHAPE: usize = 4;

/// A link shape's world pose, rounded core and bounding sphere (world centre, radius).
#[derive(Debug, Clone, Copy)]
struct Hoisted {
    pose: Isometry3<f64>,
    core: Option<Rounded>,
    center: Point3<f64>,
    radius: f64,
}

impl Hoisted {
    /// The shape's into `slot` (in place: no copy of it), returned. `with_center`: whether
    /// the bounding sphere's centre is wanted (only a link of several shapes tests it; the
    /// origin stands in otherwise).
    fn fill<'a>(
        slot: &'a mut Option<Self>,
        shape: &crate::model::CollisionShape,
        link_pose: &Isometry3<f64>,
        with_center: bool,
    ) -> &'a Self {
        let pose = link_pose * shape.pose;
        slot.insert(Self {
            pose,
            core: link_core(shape.shape.as_ref(), &pose),
            center: if with_center {
                pose * shape.bounding_sphere.center
            } else {
                Point3::origin()
            },
            radius: shape.bounding_sphere.radius,
        })
    }
}

/// The distance from `point` (world frame) to the obstacle, 0 inside, in closed form for the
/// primitives; `None` for a hull (its distance is a GJK run, too dear for a culling test).
pub(crate) fn point_distance(obstacle: &Obstacle, point: &Point3<f64>) -> Option<f64> {
    let local = || obstacle.pose.inverse_transform_point(point);
    let distance = match obstacle.shape {
        ObstacleShape::Sphere { radius } => {
            (point - Point3::from(obstacle.pose.translation.vector)).norm() - radius
        }
        ObstacleShape::Box { half_extents } => {
            let p = local();
            return Some(
                (p.coords.abs() - half_extents)
                    .sup(&Vector3::zeros())
                    .norm(),
            );
        }
        ObstacleShape::Capsule {
            half_length,
            radius,
        } => {
            let p = local();
            Vector3::new(p.x, p.y, p.z - p.z.clamp(-half_length, half_length)).norm() - radius
        }
        ObstacleShape::Cylinder {
            half_length,
            radius,
        } => {
            // Along the obstacle frame's z (the parry shape's pose offset is not needed).
            let p = local();
            let radial = (p.x.hypot(p.y) - radius).max(0.0);
            let axial = (p.z.abs() - half_length).max(0.0);
            // `hypot(x, 0) = |x|` exactly: beside the cylinder's side or its caps, one term is
            // zero and the call is not needed.
            return Some(if axial == 0.0 {
                radial
            } else if radial == 0.0 {
                axial
            } else {
                radial.hypot(axial)
            });
        }
        ObstacleShape::ConvexHull(_) => return None,
    };
    Some(distance.max(0.0))
}

/// Shapes per link whose world pose and core are computed once per link.
const HOISTED_SHAPES: usize = 8;

/// Obstacles whose bounding spheres [`link_obstacle_proximity`] tests together (the bits of a
/// `u32`); those of the first chunk it computes once per call.
const SPHERE_CHUNK: usize = 32;
const _: () = assert!(SPHERE_CHUNK <= u32::BITS as usize && SPHERE_CHUNK.is_multiple_of(4));

/// Below this length (m) a direction is taken as undefined.
const DEGENERATE: f64 = 1e-12;

/// A shape seen as a core (a point or a segment, world frame) swept by a ball of `radius`:
/// spheres and capsules.
#[derive(Debug, Clone, Copy)]
struct Rounded {
    a: Point3<f64>,
    b: Point3<f64>,
    radius: f64,
}

impl Rounded {
    fn is_point(&self) -> bool {
        self.a == self.b
    }

    /// Whether the shape is at least `reach - r` from every point of a sphere of radius `r`
    /// about `center`: its core's distance from the centre, less its radius, is a lower bound
    /// on its distance from anything in the sphere; compared squared (no root).
    fn clear_of(&self, center: &Point3<f64>, reach: f64) -> bool {
        let along = self.b - self.a;
        let length_squared = along.norm_squared();
        let t = if length_squared > 0.0 {
            ((center - self.a).dot(&along) / length_squared).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let bound = reach + self.radius;
        (self.a + along * t - center).norm_squared() >= bound * bound
    }
}

/// The link shape as a rounded core, when it is a ball or a capsule.
fn link_core(shape: &dyn Shape, pose: &Isometry3<f64>) -> Option<Rounded> {
    // One call for the shape's kind, not a downcast per kind tried.
    match shape.as_typed_shape() {
        TypedShape::Ball(ball) => {
            let center = Point3::from(pose.translation.vector);
            Some(Rounded {
                a: center,
                b: center,
                radius: ball.radius,
            })
        }
        TypedShape::Capsule(capsule) => Some(Rounded {
            a: pose * capsule.segment.a,
            b: pose * capsule.segment.b,
            radius: capsule.radius,
        }),
        _ => None,
    }
}

/// The obstacle as a rounded core, when it is a sphere or a capsule.
fn obstacle_core(shape: &ObstacleShape, pose: &Isometry3<f64>) -> Option<Rounded> {
    match *shape {
        ObstacleShape::Sphere { radius } => {
            let center = Point3::from(pose.translation.vector);
            Some(Rounded {
                a: center,
                b: center,
                radius,
            })
        }
        ObstacleShape::Capsule {
            half_length,
            radius,
        } => Some(Rounded {
            a: pose * Point3::new(0.0, 0.0, -half_length),
            b: pose * Point3::new(0.0, 0.0, half_length),
            radius,
        }),
        _ => None,
    }
}

/// The closest pair between one link shape (at `shape_pose`) and one obstacle (its parry shape
/// at `obstacle_pose`); `None` when they are farther apart than `prediction`.
///
/// # Behavior
/// Spheres and capsules are handled as their core (point or segment) swept by a radius: two
/// rounded shapes get the closed form of segment–segment distance, exact and without dispatch
/// (the fast path for the common sphere obstacle against the capsules and spheres of an arm);
/// a capsule whose segment is apart from a box gets the closed form of segment–box distance;
/// a rounded shape against any other box, cylinder or hull runs parry's query on the core,
/// which for a point is an exact projection and for a segment against a polytope converges
/// exactly, where the rounded shape itself would leave GJK at its tolerance. Other pairs go to
/// parry as they are.
#[cfg(test)]
fn narrow_phase(
    link_shape: &dyn Shape,
    shape_pose: &Isometry3<f64>,
    obstacle: &Obstacle,
    prediction: f64,
) -> Option<Pair> {
    let link = link_core(link_shape, shape_pose);
    narrow_phase_with_core(link_shape, shape_pose, link.as_ref(), obstacle, prediction)
}

/// `narrow_phase` (the behaviour described there) with the link shape's rounded core
/// (`link_core`) already computed.
fn narrow_phase_with_core(
    link_shape: &dyn Shape,
    shape_pose: &Isometry3<f64>,
    link: Option<&Rounded>,
    obstacle: &Obstacle,
    prediction: f64,
) -> Option<Pair> {
    // A sphere's or capsule's frame is its parry shape's (no pose offset); the shape's pose is
    // formed only for parry's queries.
    let other = obstacle_core(&obstacle.shape, &obstacle.pose);
    match (link, other) {
        (Some(link), Some(other)) => Some(rounded_pair(link, &other)),
        // A capsule against a polytope: its segment, grown by the radius afterwards; in closed
        // form when the segment is apart from a box.
        (Some(link), None) if !link.is_point() => {
            // A capsule whose segment clears a box's or cylinder's bounding sphere by the
            // prediction and its radius is out of reach: no exact query (the link's bounding
            // sphere, which let the pair through, is a poor bound for a long capsule).
            if let Some(radius) = primitive_bounding_radius(&obstacle.shape) {
                let center = Point3::from(obstacle.pose.translation.vector);
                if link.clear_of(&center, prediction + radius) {
                    return None;
                }
            }
            if let ObstacleShape::Box { half_extents } = &obstacle.shape {
                if let Some(pair) = segment_box_pair(link, half_extents, &obstacle.pose) {
                    return Some(pair);
                }
            }
            obstacle.shape.with_shape(|obstacle_shape| {
                generic_pair(
                    &Segment::new(link.a, link.b),
                    &Isometry3::identity(),
                    link.radius,
                    obstacle_shape,
                    &obstacle.shape_pose(),
                    0.0,
                    prediction,
                )
            })
        }
        (None, Some(other)) if !other.is_point() => generic_pair(
            link_shape,
            shape_pose,
            0.0,
            &Segment::new(other.a, other.b),
            &Isometry3::identity(),
            other.radius,
            prediction,
        ),
        // A ball against a polytope (parry's ball queries are exact projections already), or
        // two polytopes: the shapes as they are.
        _ => obstacle.shape.with_shape(|obstacle_shape| {
            generic_pair(
                link_shape,
                shape_pose,
                0.0,
                obstacle_shape,
                &obstacle.shape_pose(),
                0.0,
                prediction,
            )
        }),
    }
}

/// The closest pair between two rounded shapes, link first, in closed form.
fn rounded_pair(link: &Rounded, other: &Rounded) -> Pair {
    let (on_link, on_other) = closest_points_segments(&link.a, &link.b, &other.a, &other.b);
    let (normal, gap) = match Unit::try_new_and_get(on_link - on_other, DEGENERATE) {
        Some((normal, gap)) => (normal, gap),
        // The cores meet: no direction is singled out by the geometry; take one perpendicular
        // to both cores (to the one that has a direction, or z) so the answer is reproducible.
        None => {
            let (d1, d2) = (link.b - link.a, other.b - other.a);
            let normal = Unit::try_new(d1.cross(&d2), DEGENERATE)
                .unwrap_or_else(|| perpendicular(if d1.norm() > DEGENERATE { &d1 } else { &d2 }));
            (normal, 0.0)
        }
    };
    Pair {
        distance: gap - link.radius - other.radius,
        point_on_link: on_link - normal.into_inner() * link.radius,
        point_on_obstacle: on_other + normal.into_inner() * other.radius,
        normal,
    }
}

/// The closest pair between a rounded link shape on a segment and a box (`half_extents`, centred
/// on `pose`'s origin along its axes), in closed form; `None` when the segment touches or
/// enters the box (the penetration is parry's).
///
/// # Behavior
/// In the box's frame the squared distance of `p(s) = a + s (b - a)` to the box is
/// `f(s) = sum_i max(0, |p_i(s)| - h_i)^2`: convex and continuously differentiable, its
/// derivative piecewise linear with a kink where `p_i(s) = +-h_i`. The minimiser over `[0, 1]`
/// is an end where `f'` points outwards, else the root of `f'` on the piece between kinks where
/// it changes sign, where `f'` is linear with the clamp of each axis fixed. The box point is the
/// clamp of `p(s)`; both are exact up to rounding, where GJK stops at its tolerance.
fn segment_box_pair(
    link: &Rounded,
    half_extents: &Vector3<f64>,
    pose: &Isometry3<f64>,
) -> Option<Pair> {
    let start = pose.inverse_transform_point(&link.a).coords;
    let direction = pose.inverse_transform_point(&link.b).coords - start;
    // `f'(s) / 2` at `s`, and the clamp of each axis there: -1 below the box, 1 above, 0 within.
    let side = |s: f64| {
        let p = start + direction * s;
        Vector3::from_fn(|i, _| {
            if p[i] > half_extents[i] {
                1.0
            } else if p[i] < -half_extents[i] {
                -1.0
            } else {
                0.0
            }
        })
    };
    // On a piece where every axis keeps its clamp `c`, `f'(s) / 2 = alpha + beta s`.
    let slope = |c: &Vector3<f64>| {
        let mut alpha = 0.0;
        let mut beta = 0.0;
        for i in 0..3 {
            if c[i] != 0.0 {
                alpha += (start[i] - c[i] * half_extents[i]) * direction[i];
                beta += direction[i] * direction[i];
            }
        }
        (alpha, beta)
    };
    let derivative = |s: f64| {
        let (alpha, beta) = slope(&side(s));
        alpha + beta * s
    };
    let parameter = if derivative(0.0) >= 0.0 {
        0.0
    } else if derivative(1.0) <= 0.0 {
        1.0
    } else {
        // The kinks inside (0, 1), in order; `f'` rises through them from below 0 to above.
        let mut kinks = [1.0; 6];
        let mut count = 0;
        for i in 0..3 {
            if direction[i] != 0.0 {
                for bound in [-half_extents[i], half_extents[i]] {
                    let s = (bound - start[i]) / direction[i];
                    if s > 0.0 && s < 1.0 {
                        kinks[count] = s;
                        count += 1;
                    }
                }
            }
        }
        let kinks = &mut kinks[..count];
        kinks.sort_unstable_by(f64::total_cmp);
        // The piece where `f'` turns non-negative, and the root of its line there.
        let mut low = 0.0;
        let mut root = None;
        for &high in kinks.iter().chain([&1.0]) {
            if derivative(high) >= 0.0 {
                let (alpha, beta) = slope(&side(0.5 * (low + high)));
                root = Some(if beta > 0.0 {
                    (-alpha / beta).clamp(low, high)
                } else {
                    low
                });
                break;
            }
            low = high;
        }
        root?
    };
    let on_segment = Point3::from(start + direction * parameter);
    let on_box = Point3::from(
        on_segment
            .coords
            .zip_map(half_extents, |p, h| p.clamp(-h, h)),
    );
    let (normal, gap) = Unit::try_new_and_get(on_segment - on_box, DEGENERATE)?;
    let normal = pose.rotation * normal;
    let on_segment = pose * on_segment;
    Some(Pair {
        distance: gap - link.radius,
        point_on_link: on_segment - normal.into_inner() * link.radius,
        point_on_obstacle: pose * on_box,
        normal,
    })
}

/// The closest points of segments `p1`–`q1` and `p2`–`q2` (either may be a single point).
///
/// # Behavior
/// Minimises `|p1 + s d1 - p2 - t d2|` over `s, t` in `[0, 1]` (Ericson, Real-Time Collision
/// Detection, 5.1.9); for parallel segments one of the closest pairs is returned.
fn closest_points_segments(
    p1: &Point3<f64>,
    q1: &Point3<f64>,
    p2: &Point3<f64>,
    q2: &Point3<f64>,
) -> (Point3<f64>, Point3<f64>) {
    let (d1, d2, r) = (q1 - p1, q2 - p2, p1 - p2);
    let (a, e, f) = (d1.norm_squared(), d2.norm_squared(), d2.dot(&r));
    let tiny = DEGENERATE * DEGENERATE;
    let (s, t) = if a <= tiny && e <= tiny {
        (0.0, 0.0)
    } else if a <= tiny {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= tiny {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denominator = a * e - b * b;
            let s = if denominator > tiny * a * e {
                ((b * f - c * e) / denominator).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let t = (b * s + f) / e;
            if t < 0.0 {
                ((-c / a).clamp(0.0, 1.0), 0.0)
            } else if t > 1.0 {
                (((b - c) / a).clamp(0.0, 1.0), 1.0)
            } else {
                (s, t)
            }
        }
    };
    (p1 + d1 * s, p2 + d2 * t)
}

/// A unit vector perpendicular to `v` (any unit vector when `v` is zero).
fn perpendicular(v: &Vector3<f64>) -> Unit<Vector3<f64>> {
    let helper = if v.x.abs() < 0.9 * v.norm() || v.norm() < DEGENERATE {
        Vector3::x()
    } else {
        Vector3::y()
    };
    Unit::try_new(v.cross(&helper), DEGENERATE).unwrap_or_else(Vector3::z_axis)
}

/// parry's contact query between `shape1` (the link's, or its core) and `shape2` (the
/// obstacle's, or its core), each then grown by its radius `radius1`, `radius2`; `None` when
/// the grown shapes are farther apart than `prediction`.
fn generic_pair(
    shape1: &dyn Shape,
    pose1: &Isometry3<f64>,
    radius1: f64,
    shape2: &dyn Shape,
    pose2: &Isometry3<f64>,
    radius2: f64,
    prediction: f64,
) -> Option<Pair> {
    let grow = |pair: Pair| Pair {
        distance: pair.distance - radius1 - radius2,
        point_on_link: pair.point_on_link - pair.normal.into_inner() * radius1,
        point_on_obstacle: pair.point_on_obstacle + pair.normal.into_inner() * radius2,
        normal: pair.normal,
    };
    match query::contact(pose1, shape1, pose2, shape2, prediction + radius1 + radius2) {
        Ok(Some(contact)) => Some(grow(Pair {
            distance: contact.dist,
            point_on_link: contact.point1,
            point_on_obstacle: contact.point2,
            // normal1 points out of the link towards the obstacle.
            normal: -contact.normal1,
        })),
        // Every pair of convex shapes is supported; `Err` cannot happen for the shapes a model
        // and an obstacle can hold.
        Err(_) => None,
        // No contact within `prediction`, or parry's penetration solver (EPA) gave up on an
        // intersecting pair: tell the two apart so a penetration is never lost.
        Ok(None) => match query::intersection_test(pose1, shape1, pose2, shape2) {
            Ok(true) => Some(grow(penetration_fallback(shape1, pose1, shape2, pose2))),
            _ => None,
        },
    }
}

/// An estimate for an intersecting pair whose exact penetration parry could not find: the
/// link shape's centre against the obstacle's surface.
///
/// # Behavior
/// When the link shape's centre is inside the obstacle, the distance is minus its depth and
/// the normal the shortest way out for it; when outside, the pair is reported as touching at
/// the obstacle's surface point nearest to that centre. Either way the distance is at most 0
/// and the normal is a unit vector.
fn penetration_fallback(
    link_shape: &dyn Shape,
    shape_pose: &Isometry3<f64>,
    obstacle_shape: &dyn Shape,
    obstacle_pose: &Isometry3<f64>,
) -> Pair {
    let link_center = shape_pose * link_shape.compute_local_bounding_sphere().center;
    let projection = obstacle_shape.project_point(obstacle_pose, &link_center, false);
    let obstacle_center = Point3::from(obstacle_pose.translation.vector);
    let outward = |v: Vector3<f64>| {
        Unit::try_new(v, DEGENERATE)
            .or_else(|| Unit::try_new(link_center - obstacle_center, DEGENERATE))
            .unwrap_or_else(Vector3::z_axis)
    };
    if projection.is_inside {
        let to_surface = projection.point - link_center;
        Pair {
            distance: -to_surface.norm(),
            point_on_link: link_center,
            point_on_obstacle: projection.point,
            normal: outward(to_surface),
        }
    } else {
        Pair {
            distance: 0.0,
            point_on_link: projection.point,
            point_on_obstacle: projection.point,
            normal: outward(link_center - projection.point),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d_f64::shape::{Ball, Capsule};

    fn sphere(center: Point3<f64>, radius: f64) -> Obstacle {
        Obstacle::sphere(center, radius)
    }

    /// The closed form against parry's exact ball query, ball and capsule links, apart and
    /// penetrating.
    #[test]
    fn sphere_closed_form_matches_parry() {
        let capsule = Capsule::new_z(0.2, 0.05);
        let ball = Ball::new(0.07);
        let pose = Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.3, -0.5, 0.2));
        let mut penetrating = 0;
        for i in 0..400 {
            let f = i as f64;
            let center = Point3::new(
                0.1 + 0.2 * (0.37 * f).sin(),
                -0.2 + 0.2 * (0.53 * f).cos(),
                0.3 + 0.3 * (0.71 * f).sin(),
            );
            let radius = 0.02 + 0.1 * (0.13 * f).sin().abs();
            let obstacle = sphere(center, radius);
            for link_shape in [&capsule as &dyn Shape, &ball as &dyn Shape] {
                let fast = narrow_phase(link_shape, &pose, &obstacle, 10.0).unwrap();
                let contact =
                    query::contact(&pose, link_shape, &obstacle.pose, &Ball::new(radius), 10.0)
                        .unwrap()
                        .unwrap();
                assert!((fast.distance - contact.dist).abs() < 1e-12, "{i}");
                assert!((fast.point_on_link - contact.point1).norm() < 1e-12);
                assert!((fast.point_on_obstacle - contact.point2).norm() < 1e-12);
                assert!((fast.normal.into_inner() + contact.normal1.into_inner()).norm() < 1e-12);
                penetrating += usize::from(fast.distance < 0.0);
            }
        }
        assert!(
            penetrating > 20,
            "too few penetrating samples: {penetrating}"
        );
    }

    /// The closed-form point distance of the culling tests against parry's, for every
    /// primitive, from points inside, on the caps' and edges' sides and far away.
    #[test]
    fn point_distance_matches_parry() {
        let pose = Isometry3::new(Vector3::new(0.2, -0.1, 0.4), Vector3::new(0.7, -0.3, 1.1));
        let shapes = [
            ObstacleShape::Sphere { radius: 0.1 },
            ObstacleShape::Box {
                half_extents: Vector3::new(0.05, 0.2, 0.1),
            },
            ObstacleShape::Capsule {
                half_length: 0.15,
                radius: 0.04,
            },
            ObstacleShape::Cylinder {
                half_length: 0.12,
                radius: 0.06,
            },
        ];
        let mut inside = 0;
        for shape in shapes {
            let obstacle = Obstacle {
                shape,
                pose,
                velocity: Vector3::zeros(),
            };
            let shape_pose = obstacle.shape_pose();
            for i in 0..500 {
                let f = i as f64;
                let scale = 0.05 + 0.4 * (0.29 * f).sin().abs();
                let point = pose
                    * Point3::new(
                        scale * (0.37 * f).sin(),
                        scale * (0.53 * f).cos(),
                        scale * (0.71 * f).sin(),
                    );
                let ours = point_distance(&obstacle, &point).unwrap();
                let parry = obstacle
                    .shape
                    .with_shape(|s| s.distance_to_point(&shape_pose, &point, true));
                assert!((ours - parry).abs() < 1e-12, "{i}: {ours} vs {parry}");
                inside += usize::from(parry == 0.0);
            }
        }
        assert!(inside > 50, "too few points inside: {inside}");
        let hull = Obstacle {
            shape: ObstacleShape::convex_hull(
                "points",
                &[
                    Point3::origin(),
                    Point3::new(0.1, 0.0, 0.0),
                    Point3::new(0.0, 0.1, 0.0),
                    Point3::new(0.0, 0.0, 0.1),
                ],
            )
            .unwrap(),
            pose,
            velocity: Vector3::zeros(),
        };
        assert_eq!(point_distance(&hull, &Point3::origin()), None);
    }

    /// Segment–segment closest points against a brute-force search over both parameters.
    #[test]
    fn segment_closest_points_match_brute_force() {
        let point =
            |f: f64, k: f64| Point3::new((k * f).sin(), (1.3 * k * f).cos(), (0.7 * k * f).sin());
        for i in 0..200 {
            let f = i as f64;
            let (p1, q1, p2) = (point(f, 0.31), point(f, 0.47), point(f, 0.59));
            // Every tenth pair parallel, every seventh a point.
            let q2 = if i % 10 == 0 {
                p2 + (q1 - p1) * 0.5
            } else if i % 7 == 0 {
                p2
            } else {
                point(f, 0.83)
            };
            let (c1, c2) = closest_points_segments(&p1, &q1, &p2, &q2);
            let best = (0..=100)
                .flat_map(|s| (0..=100).map(move |t| (s as f64 / 100.0, t as f64 / 100.0)))
                .map(|(s, t)| ((p1 + (q1 - p1) * s) - (p2 + (q2 - p2) * t)).norm())
                .fold(f64::INFINITY, f64::min);
            let ours = (c1 - c2).norm();
            assert!(
                ours <= best + 1e-12 && ours > best - 1e-2,
                "{i}: {ours} vs {best}"
            );
        }
    }

    /// Capsule against capsule: the closed form against GJK, which only gets close.
    #[test]
    fn capsule_capsule_closed_form_matches_gjk() {
        let link = Capsule::new_z(0.2, 0.05);
        let pose = Isometry3::new(Vector3::new(0.0, 0.0, 0.3), Vector3::new(0.4, 0.1, 0.0));
        for i in 0..100 {
            let f = i as f64;
            let obstacle = Obstacle {
                shape: ObstacleShape::Capsule {
                    half_length: 0.15,
                    radius: 0.04,
                },
                pose: Isometry3::new(
                    Vector3::new(
                        0.3 * (0.7 * f).sin(),
                        0.3 * (1.1 * f).cos(),
                        0.3 + 0.3 * (0.3 * f).sin(),
                    ),
                    Vector3::new((0.2 * f).sin(), (0.5 * f).cos(), 0.1 * f),
                ),
                velocity: Vector3::zeros(),
            };
            let ours = narrow_phase(&link, &pose, &obstacle, 10.0).unwrap();
            let gjk = query::contact(
                &pose,
                &link,
                &obstacle.pose,
                &Capsule::new_z(0.15, 0.04),
                10.0,
            )
            .unwrap()
            .unwrap();
            if gjk.dist > 1e-3 {
                assert!(
                    (ours.distance - gjk.dist).abs() < 1e-4,
                    "{i}: {ours:?} vs {gjk:?}"
                );
                assert!(
                    ours.distance <= gjk.dist + 1e-12,
                    "GJK bounds the distance from above"
                );
            }
        }
    }

    /// Capsule against box: the closed form against GJK (which bounds the distance from above)
    /// and against a fine search along the segment with the exact point-box distance, apart
    /// and grazing; a segment in the box is left to parry.
    #[test]
    fn capsule_box_closed_form_matches_gjk_and_a_search() {
        let half_extents = Vector3::new(0.05, 0.08, 0.03);
        let cuboid = Cuboid::new(half_extents);
        let (mut apart, mut inside, mut end_points) = (0, 0, 0);
        for i in 0..400 {
            let f = i as f64;
            let pose = Isometry3::new(
                Vector3::new(
                    0.1 * (0.3 * f).sin(),
                    0.1 * (0.7 * f).cos(),
                    0.05 * (1.1 * f).sin(),
                ),
                Vector3::new((0.2 * f).sin(), (0.5 * f).cos(), 0.1 * f),
            );
            let point = |k: f64| {
                Point3::new(
                    0.15 * (k * f).sin(),
                    0.15 * (1.3 * k * f).cos(),
                    0.1 * (0.7 * k * f).sin(),
                )
            };
            let link = Rounded {
                a: point(0.31),
                b: point(0.47),
                radius: 0.02,
            };
            // parry's contact of the segment with the box, within `prediction`.
            let gjk_contact = |prediction: f64| {
                query::contact(
                    &Isometry3::identity(),
                    &Segment::new(link.a, link.b),
                    &pose,
                    &cuboid,
                    prediction,
                )
                .unwrap()
                .unwrap()
            };
            let Some(pair) = segment_box_pair(&link, &half_extents, &pose) else {
                // The segment meets the box: parry's answer is a penetration.
                let contact = gjk_contact(0.0);
                assert!(contact.dist <= 1e-9, "{i}: {contact:?}");
                inside += 1;
                continue;
            };
            apart += 1;
            let gap = pair.distance + link.radius;
            let gjk = gjk_contact(1.0);
            assert!(
                (gap - gjk.dist).abs() < 1e-9,
                "{i}: {gap} vs GJK {}",
                gjk.dist
            );
            assert!(
                gap <= gjk.dist + 1e-12,
                "{i}: GJK bounds the distance from above"
            );
            let box_distance = |p: &Point3<f64>| {
                let local = pose.inverse_transform_point(p).coords;
                (local.abs() - half_extents).sup(&Vector3::zeros()).norm()
            };
            let searched = (0..=20_000)
                .map(|k| box_distance(&(link.a + (link.b - link.a) * (k as f64 / 20_000.0))))
                .fold(f64::INFINITY, f64::min);
            assert!(gap <= searched + 1e-12 && gap > searched - 1e-6, "{i}");
            // The witnesses: on the box's surface, and the normal along their difference.
            let on_segment = pair.point_on_link + pair.normal.into_inner() * link.radius;
            assert!(box_distance(&pair.point_on_obstacle) < 1e-12);
            assert!((box_distance(&on_segment) - gap).abs() < 1e-12);
            assert!(((on_segment - pair.point_on_obstacle).norm() - gap).abs() < 1e-12);
            end_points += usize::from(
                (on_segment - link.a).norm() < 1e-12 || (on_segment - link.b).norm() < 1e-12,
            );
        }
        assert!(apart > 200 && inside > 10, "apart {apart}, inside {inside}");
        assert!(
            end_points > 20 && end_points < apart - 20,
            "end points {end_points}"
        );
    }

    /// The fallback for a failed penetration query: a ball whose centre is inside a box.
    #[test]
    fn penetration_fallback_points_the_shortest_way_out() {
        let ball = Ball::new(0.1);
        let cuboid = Cuboid::new(Vector3::new(1.0, 1.0, 1.0));
        let pair = penetration_fallback(
            &ball,
            &Isometry3::translation(0.0, 0.0, 0.7),
            &cuboid,
            &Isometry3::identity(),
        );
        assert!((pair.distance + 0.3).abs() < 1e-12);
        assert!((pair.normal.into_inner() - Vector3::z()).norm() < 1e-12);
        let outside = penetration_fallback(
            &ball,
            &Isometry3::translation(0.0, 0.0, 1.05),
            &cuboid,
            &Isometry3::identity(),
        );
        assert_eq!(outside.distance, 0.0);
        assert!((outside.normal.into_inner() - Vector3::z()).norm() < 1e-12);
    }

    /// An edge `at_an_end` skips is one whose closest point the query puts at an end, so the
    /// skip changes no edge row: edges in every direction from points around a turned box, and
    /// edges whose slope at an end is just above the least the skip asks.
    #[test]
    fn edges_skipped_at_an_end_end_there_in_the_query() {
        let pose = Isometry3::new(Vector3::new(0.2, -0.1, 0.4), Vector3::new(0.7, -0.3, 1.1));
        let obstacle = Obstacle {
            shape: ObstacleShape::Box {
                half_extents: Vector3::new(0.05, 0.2, 0.1),
            },
            pose,
            velocity: Vector3::zeros(),
        };
        let vertex = |world: Point3<f64>| Vertex {
            world,
            distance: point_distance(&obstacle, &world).unwrap(),
            away: box_gradient(&obstacle, &world),
        };
        let (mut skipped, mut kept) = (0, 0);
        for band in [CORNER_BAND_FLOOR, 0.3] {
            let least_slope = END_SKIP_MARGIN * GJK_RELATIVE_TOLERANCE * band / EDGE_END;
            for i in 0..1500 {
                let f = i as f64;
                let scale = 0.12 + 0.15 * (0.29 * f).sin().abs();
                let a = pose
                    * Point3::new(
                        scale * (0.37 * f).sin(),
                        1.5 * scale * (0.53 * f).cos(),
                        scale * (0.71 * f).sin(),
                    );
                let Some(away) = box_gradient(&obstacle, &a) else {
                    continue;
                };
                let random = Vector3::new((1.3 * f).sin(), (1.7 * f).cos(), (2.3 * f).sin());
                let across = (random - away * away.dot(&random)).normalize();
                let direction = if i % 2 == 0 {
                    random.normalize()
                } else {
                    // Just above the least slope that is skipped.
                    let slope = least_slope * (1.0 + 0.01 * (f * 0.1).sin().abs());
                    away * slope + across * (1.0 - slope * slope).sqrt()
                };
                let length = 0.01 + 0.3 * (0.43 * f).cos().abs();
                let b = a + direction * length;
                let (end_a, end_b) = (vertex(a), vertex(b));
                if !at_an_end(&end_a, &end_b, length, band) {
                    kept += 1;
                    continue;
                }
                skipped += 1;
                let closest = narrow_phase_with_core(
                    &Segment::new(a, b),
                    &Isometry3::identity(),
                    Some(&Rounded { a, b, radius: 0.0 }),
                    &obstacle,
                    1.0,
                )
                .expect("within the prediction");
                let point = closest.point_on_link;
                assert!(
                    (point - a).norm() <= EDGE_END || (point - b).norm() <= EDGE_END,
                    "edge {i}, band {band}: closest point {point} inside the edge from {a} to {b}"
                );
            }
        }
        assert!(
            skipped > 1000 && kept > 500,
            "skipped {skipped}, kept {kept}"
        );
    }
}
