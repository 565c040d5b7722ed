//! The robot model: what the robot is, built once and shared read-only (the model half of the
//! model/data split; the scratch data of one evaluation lives in [`crate::KinematicsData`]).

use nalgebra::{Isometry3, Point3, Unit, Vector3};
use parry3d_f64::shape::SharedShape;

use crate::error::{Error, Result};

/// How an actuated joint moves its child link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, within position limits.
    Revolute,
    /// Rotation about the axis without position limits.
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

/// Position and velocity limits of one joint, in rad (m for prismatic) and rad/s (m/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lowest position; `-inf` for a continuous joint.
    pub lower: f64,
    /// Highest position; `+inf` for a continuous joint.
    pub upper: f64,
    /// Largest speed in either direction; `+inf` where the description gives none.
    pub velocity: f64,
}

/// One actuated joint of the chain. Joint `i` moves link `i + 1`.
#[derive(Debug, Clone)]
pub struct Joint {
    /// The joint's name in the robot description.
    pub name: String,
    /// Revolute, continuous or prismatic.
    pub kind: JointKind,
    /// `parentMjoint`: the joint frame at zero position, in the frame of link `i` (fixed joints
    /// between the two are folded in).
    pub origin: Isometry3<f64>,
    /// The joint axis in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    /// Position and velocity limits.
    pub limits: JointLimits,
}

/// One collision shape rigidly attached to a link.
#[derive(Clone)]
pub struct CollisionShape {
    /// The convex shape (a mesh becomes one convex hull per convex piece, each a shape).
    pub shape: SharedShape,
    /// `linkMshape`: the shape's pose in its link's frame.
    pub pose: Isometry3<f64>,
    /// The description's link the shape came from (differs from the link's own name where a
    /// fixed joint was folded in).
    pub source_link: String,
    /// A sphere enclosing the shape, in the shape's own frame (before `pose`): parry's
    /// local bounding sphere, computed once here because a hull's is a scan of its points.
    pub bounding_sphere: BoundingSphere,
}

impl CollisionShape {
    /// A shape at `pose` in its link's frame, with its bounding sphere computed.
    pub fn new(shape: SharedShape, pose: Isometry3<f64>, source_link: impl Into<String>) -> Self {
        let sphere = shape.compute_local_bounding_sphere();
        Self {
            bounding_sphere: BoundingSphere {
                center: *sphere.center(),
                radius: sphere.radius(),
            },
            shape,
            pose,
            source_link: source_link.into(),
        }
    }
}

impl std::fmt::Debug for CollisionShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CollisionShape")
            .field("shape", &self.shape.shape_type())
            .field("pose", &self.pose)
            .field("source_link", &self.source_link)
            .field("bounding_sphere", &self.bounding_sphere)
            .finish()
    }
}

/// A sphere that encloses something, used to cull far pairs before exact queries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundingSphere {
    /// Centre, in the frame stated where the sphere is stored.
    pub center: Point3<f64>,
    /// Radius in m.
    pub radius: f64,
}

/// A rigid body of the chain: one link of the description and every link fixed to it.
#[derive(Debug, Clone)]
pub struct Link {
    /// The name of the description's link that starts this body.
    pub name: String,
    /// Every description link folded into this body through fixed joints, the first being `name`.
    pub merged_links: Vec<String>,
    /// `bodyMlink`: the frame of each of [`Link::merged_links`] in this body's frame (the
    /// identity for the first), in the same order.
    pub merged_link_frames: Vec<Isometry3<f64>>,
    /// The collision shapes, in this link's frame.
    pub shapes: Vec<CollisionShape>,
    /// A sphere enclosing every shape, in this link's frame; `None` without shapes.
    pub bounding_sphere: Option<BoundingSphere>,
}

/// Where the end effector sits: a frame fixed to the last link.
#[derive(Debug, Clone)]
pub struct EndEffector {
    /// The description's link that is the end effector (the chain's tip).
    pub name: String,
    /// Index of the link it is fixed to.
    pub link: usize,
    /// `linkMee`: the end-effector frame in that link's frame.
    pub offset: Isometry3<f64>,
}

/// A serial robot arm: links `0..=n` (0 is the base, fixed in the world) and `n` actuated joints.
///
/// Built once (usually by [`RobotModel::from_urdf_file`]) and shared read-only; it is `Send` and
/// `Sync`, so one model serves many threads.
#[derive(Debug, Clone)]
pub struct RobotModel {
    /// The robot's name in its description.
    pub name: String,
    /// The actuated joints from base to tip.
    pub joints: Vec<Joint>,
    /// The rigid bodies from base to tip; `links.len() == joints.len() + 1`.
    pub links: Vec<Link>,
    /// The end-effector frame.
    pub end_effector: EndEffector,
}

impl RobotModel {
    /// Number of actuated joints (the length of `q`).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The joint names from base to tip.
    pub fn joint_names(&self) -> Vec<&str> {
        self.joints.iter().map(|j| j.name.as_str()).collect()
    }

    /// Index of the link whose body contains the description link `name` (merged links count).
    ///
    /// # Errors
    /// [`Error::UnknownLink`], listing the known names.
    pub fn link_index(&self, name: &str) -> Result<usize> {
        self.links
            .iter()
            .position(|l| l.merged_links.iter().any(|m| m == name))
            .ok_or_else(|| Error::UnknownLink {
                name: name.to_string(),
                known: self
                    .links
                    .iter()
                    .flat_map(|l| l.merged_links.iter().map(String::as_str))
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// The body containing the description link `name` and that link's frame in the body's
    /// frame (`bodyMlink`; the identity unless `name` was folded in through fixed joints).
    ///
    /// # Errors
    /// [`Error::UnknownLink`], listing the known names.
    pub fn description_link(&self, name: &str) -> Result<(usize, Isometry3<f64>)> {
        let index = self.link_index(name)?;
        let link = &self.links[index];
        let offset = link
            .merged_links
            .iter()
            .zip(&link.merged_link_frames)
            .find_map(|(m, frame)| (m == name).then_some(*frame))
            .unwrap_or_else(Isometry3::identity);
        Ok((index, offset))
    }

    /// Checks that `q` has one finite value per joint.
    ///
    /// # Errors
    /// [`Error::WrongLength`] or [`Error::InvalidInput`] naming `q` or `q[i]`.
    pub fn check_joint_positions(&self, q: &[f64]) -> Result<()> {
        if q.len() != self.dof() {
            return Err(Error::WrongLength {
                field: "q".into(),
                expected: self.dof(),
                got: q.len(),
            });
        }
        crate::error::ensure_all_finite("q", q)
    }
}

impl Link {
    /// Recomputes [`Link::bounding_sphere`] from the shapes.
    pub(crate) fn update_bounding_sphere(&mut self) {
        let spheres: Vec<_> = self
            .shapes
            .iter()
            .map(|s| s.shape.compute_bounding_sphere(&s.pose))
            .collect();
        self.bounding_sphere = enclosing_sphere(
            spheres
                .iter()
                .map(|s| (*s.center(), s.radius()))
                .collect::<Vec<_>>()
                .as_slice(),
        );
    }
}

/// A sphere enclosing the given spheres: centred on their mean centre, not minimal, but tight
/// enough for culling.
fn enclosing_sphere(spheres: &[(Point3<f64>, f64)]) -> Option<BoundingSphere> {
    if spheres.is_empty() {
        return None;
    }
    let center = Point3::from(
        spheres
            .iter()
            .fold(Vector3::zeros(), |acc, (c, _)| acc + c.coords)
            / spheres.len() as f64,
    );
    let radius = spheres
        .iter()
        .map(|(c, r)| (c - center).norm() + r)
        .fold(0.0, f64::max);
    Some(BoundingSphere { center, radius })
}
