//! Every conversion from URDF to the robot model lives here.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use parry3d_f64::shape::SharedShape;

use crate::error::{Error, Result};
use crate::mesh;
pub use crate::mesh::{MAX_HULL_POINTS, MAX_MESH_BYTES, MAX_MESH_TRIANGLES};
use crate::model::{CollisionShape, EndEffector, Joint, JointKind, JointLimits, Link, RobotModel};

/// The largest robot description read, in bytes (16 MiB; real ones are tens of kB).
pub const MAX_URDF_BYTES: u64 = 16 << 20;

/// The deepest nesting of XML elements accepted (64; URDF needs 5: robot, link, collision,
/// geometry, mesh). Checked before parsing, so deep input cannot exhaust the parser's stack.
pub const MAX_XML_DEPTH: usize = 64;

/// The most links (and the most joints) of a description (1,000).
pub const MAX_LINKS: usize = 1000;

/// The most distinct mesh vertices of a whole model that are hulled (60,000: twice
/// [`MAX_HULL_POINTS`], which bounds the time spent on hulls to about a second and a half here;
/// PyBullet's iiwa and panda have under 20,000).
pub const MAX_MODEL_HULL_POINTS: usize = 60_000;

/// The most convex pieces a mesh becomes (16); a mesh of more is one hull (the proximity query
/// visits every shape of a link).
pub const MAX_MESH_PIECES: usize = 16;

/// The convex hull of `points` (duplicates allowed), or `None` when they span no volume.
fn hull(mut points: Vec<Point3<f64>>) -> Option<SharedShape> {
    sort_and_dedup(&mut points);
    if !mesh::spans_volume(&points) {
        return None;
    }
    // parry's hull can panic on some degenerate inputs: a bad mesh must be an error.
    std::panic::catch_unwind(|| SharedShape::convex_hull(&points))
        .ok()
        .flatten()
}

/// Sorts `points` and drops repeats: triangle soups (STL) repeat every vertex several times; a
/// hull needs each once.
fn sort_and_dedup(points: &mut Vec<Point3<f64>>) {
    points.sort_unstable_by(|a, b| {
        a.coords
            .as_slice()
            .partial_cmp(b.coords.as_slice())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    points.dedup();
}

/// How many names an error lists before it counts the rest.
const LISTED_NAMES: usize = 10;

/// Choices made when turning a URDF into a [`RobotModel`].
#[derive(Debug, Clone, Default)]
pub struct UrdfOptions {
    /// The link fixed to the world. Default: the tree's root.
    pub base_link: Option<String>,
    /// The end-effector link. Default: the only leaf below the base; several leaves are an error
    /// that names them.
    pub tip_link: Option<String>,
    /// Folders searched for `package://NAME/...` mesh paths: `NAME` is looked up under each of
    /// them in turn; the URDF's own folder and its parents are searched after these.
    pub package_paths: Vec<PathBuf>,
    /// The folder outside which no mesh is read (after `..` and symbolic links are resolved).
    /// Default (`None`): the URDF's folder, each of [`UrdfOptions::package_paths`], and the
    /// folder of a `package://` package found in or above the URDF's folder. A mesh path that
    /// leads elsewhere (`../`, an absolute path, `/dev/zero`) is refused before it is opened.
    pub mesh_root: Option<PathBuf>,
}

impl RobotModel {
    /// Reads a URDF file and builds the serial chain from the base to the tip.
    ///
    /// # Behavior
    /// Revolute, continuous and prismatic joints on the base–tip path become the model's joints.
    /// Fixed joints are folded into their parent body: a fixed joint on the path joins its child
    /// to the body before it (a fixed chain at the tip becomes the end-effector offset), and
    /// every subtree hanging off a body through fixed joints only (a sensor, a tool) joins that
    /// body too, since it moves with it. A subtree hanging off the path through a revolute,
    /// continuous or prismatic joint (a gripper's fingers past the tip) joins the body held at
    /// that joint's zero position (the nearest limit when 0 is outside them): the model does
    /// not move it, but its links are avoided where they stand at rest. Links behind floating,
    /// planar or spherical joints are left out. Meshes (STL, OBJ) are read relative to the URDF or through `package://`
    /// ([`UrdfOptions::package_paths`]) inside [`UrdfOptions::mesh_root`], scaled, and reduced
    /// to one convex hull per convex piece (OBJ objects or groups, STL connected components, up
    /// to [`MAX_MESH_PIECES`]); capsules and cylinders stand along their local z axis, as URDF
    /// has them.
    ///
    /// # Errors
    /// [`Error::UrdfRead`] for a missing or malformed file, [`Error::UrdfInvalid`] for a
    /// description that is not a usable chain (unsupported joint type, zero axis, tip not below
    /// the base, several leaves and no tip chosen, inverted limits, a size that is not positive,
    /// duplicate names), [`Error::Mesh`] for a mesh that cannot be found or read,
    /// [`Error::UnknownLink`] for a base or tip that does not exist.
    pub fn from_urdf_file(path: impl AsRef<Path>, options: &UrdfOptions) -> Result<Self> {
        let path = path.as_ref();
        let read_error = |reason: String| Error::UrdfRead {
            path: path.display().to_string(),
            reason,
        };
        let bytes = mesh::read_regular_file(path, MAX_URDF_BYTES).map_err(read_error)?;
        let text =
            String::from_utf8(bytes).map_err(|e| read_error(format!("not UTF-8 text: {e}")))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        from_urdf_str_at(&text, &path.display().to_string(), dir, options)
    }

    /// Builds a model from URDF text; relative mesh paths resolve against `base_dir`.
    ///
    /// # Errors
    /// As [`RobotModel::from_urdf_file`]; errors about the description name it `<urdf text>`.
    pub fn from_urdf_str(text: &str, base_dir: &Path, options: &UrdfOptions) -> Result<Self> {
        from_urdf_str_at(text, "<urdf text>", base_dir, options)
    }
}

/// Parses URDF text, turning a panic of the XML layer (should there be one) into an error.
///
/// # Errors
/// [`Error::UrdfRead`] for text beyond [`MAX_URDF_BYTES`] or [`MAX_XML_DEPTH`], or that does
/// not parse; [`Error::UrdfInvalid`] for more than [`MAX_LINKS`] links or joints. The limits
/// are checked on the raw text first, so the parser never sees input that could exhaust it.
fn parse(text: &str, source: &str) -> Result<urdf_rs::Robot> {
    let read_error = |reason: String| Error::UrdfRead {
        path: source.to_string(),
        reason,
    };
    if text.len() as u64 > MAX_URDF_BYTES {
        return Err(read_error(format!(
            "{} bytes; at most {MAX_URDF_BYTES} bytes are read",
            text.len()
        )));
    }
    let shape = xml_shape(text.as_bytes()).map_err(read_error)?;
    for (what, count) in [("links", shape.links), ("joints", shape.joints)] {
        if count > MAX_LINKS {
            return Err(Error::UrdfInvalid {
                path: source.to_string(),
                reason: format!(
                    "the description has {count} {what}; at most {MAX_LINKS} {what} are supported"
                ),
            });
        }
    }
    match std::panic::catch_unwind(|| urdf_rs::read_from_string(text)) {
        Ok(Ok(robot)) => Ok(robot),
        Ok(Err(e)) => Err(read_error(e.to_string())),
        Err(_) => Err(read_error("the XML parser failed on this input".into())),
    }
}

/// What [`xml_shape`] finds: the `<link>` and `<joint>` elements under the root.
struct XmlShape {
    links: usize,
    joints: usize,
}

/// Scans XML text for its nesting depth and its link and joint count, without building
/// anything: comments, CDATA, processing instructions, declarations and quoted attribute
/// values are skipped; the parser judges everything else afterwards.
///
/// # Errors
/// A short reason when elements nest deeper than [`MAX_XML_DEPTH`].
fn xml_shape(bytes: &[u8]) -> std::result::Result<XmlShape, String> {
    let find = |from: usize, needle: &[u8]| {
        bytes[from..]
            .windows(needle.len())
            .position(|w| w == needle)
            .map_or(bytes.len(), |i| from + i + needle.len())
    };
    let mut shape = XmlShape {
        links: 0,
        joints: 0,
    };
    let (mut depth, mut i) = (0usize, 0usize);
    while i < bytes.len() {
        if bytes[i] != b'<' {
            i += 1;
            continue;
        }
        let rest = &bytes[i..];
        if rest.starts_with(b"<!--") {
            i = find(i + 4, b"-->");
        } else if rest.starts_with(b"<![CDATA[") {
            i = find(i + 9, b"]]>");
        } else if rest.starts_with(b"<?") {
            i = find(i + 2, b"?>");
        } else if rest.starts_with(b"<!") {
            i = find(i + 2, b">");
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            i = find(i + 2, b">");
        } else {
            let name_end = rest[1..]
                .iter()
                .position(|&b| b.is_ascii_whitespace() || b == b'>' || b == b'/')
                .map_or(rest.len(), |n| n + 1);
            let name = &rest[1..name_end];
            // The end of the tag, past quoted attribute values (which may hold '>').
            let (mut j, mut quote) = (i + name_end, None);
            while j < bytes.len() {
                match (quote, bytes[j]) {
                    (None, b'"' | b'\'') => quote = Some(bytes[j]),
                    (Some(q), b) if b == q => quote = None,
                    (None, b'>') => break,
                    _ => {}
                }
                j += 1;
            }
            let self_closing = j > i && bytes.get(j - 1) == Some(&b'/');
            depth += 1;
            if depth > MAX_XML_DEPTH {
                return Err(format!(
                    "XML elements nested deeper than {MAX_XML_DEPTH} elements (at byte {i})"
                ));
            }
            if depth == 2 {
                match name {
                    b"link" => shape.links += 1,
                    b"joint" => shape.joints += 1,
                    _ => {}
                }
            }
            if self_closing {
                depth -= 1;
            }
            i = j + 1;
        }
    }
    Ok(shape)
}

/// `names` joined with ", ", the first [`LISTED_NAMES`] of them and a count of the rest.
fn list_names<'n>(names: impl IntoIterator<Item = &'n str>) -> String {
    let names: Vec<&str> = names.into_iter().collect();
    let mut listed = names[..names.len().min(LISTED_NAMES)].join(", ");
    if names.len() > LISTED_NAMES {
        listed.push_str(&format!(" and {} more", names.len() - LISTED_NAMES));
    }
    listed
}

/// The description as a tree, with the lookups the chain building needs.
struct Tree<'a> {
    source: &'a str,
    robot: &'a urdf_rs::Robot,
    links: HashMap<&'a str, &'a urdf_rs::Link>,
    /// The joint whose child each link is.
    parent_joint: HashMap<&'a str, &'a urdf_rs::Joint>,
    /// The joints whose parent each link is, in the description's order.
    child_joints: HashMap<&'a str, Vec<&'a urdf_rs::Joint>>,
}

/// Checks that following parent joints up from every link ends at a root: with one parent per
/// link, the only other way is a cycle, which may lie apart from the root's tree.
fn check_no_cycle(
    robot: &urdf_rs::Robot,
    parent_joint: &HashMap<&str, &urdf_rs::Joint>,
) -> std::result::Result<(), String> {
    #[derive(Clone, Copy, PartialEq)]
    enum Seen {
        OnPath,
        Done,
    }
    let mut seen: HashMap<&str, Seen> = HashMap::new();
    for link in &robot.links {
        let mut path = Vec::new();
        let mut current = link.name.as_str();
        loop {
            match seen.get(current) {
                Some(Seen::Done) => break,
                Some(Seen::OnPath) => {
                    let start = path.iter().position(|l| *l == current).unwrap_or(0);
                    return Err(format!(
                        "links {} form a cycle; the description is not a tree",
                        list_names(path[start..].iter().copied())
                    ));
                }
                None => {
                    seen.insert(current, Seen::OnPath);
                    path.push(current);
                    match parent_joint.get(current) {
                        Some(joint) => current = joint.parent.link.as_str(),
                        None => break,
                    }
                }
            }
        }
        for l in path {
            seen.insert(l, Seen::Done);
        }
    }
    Ok(())
}

impl<'a> Tree<'a> {
    fn new(robot: &'a urdf_rs::Robot, source: &'a str) -> Result<Self> {
        let invalid = |reason: String| Error::UrdfInvalid {
            path: source.to_string(),
            reason,
        };
        if robot.links.is_empty() {
            return Err(invalid("the description has no link".into()));
        }
        let mut links = HashMap::new();
        for link in &robot.links {
            if links.insert(link.name.as_str(), link).is_some() {
                return Err(invalid(format!("link '{}' is defined twice", link.name)));
            }
        }
        let mut joint_names = HashSet::new();
        let mut parent_joint = HashMap::new();
        let mut child_joints: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
        for joint in &robot.joints {
            if !joint_names.insert(joint.name.as_str()) {
                return Err(invalid(format!("joint '{}' is defined twice", joint.name)));
            }
            for end in [&joint.parent.link, &joint.child.link] {
                if !links.contains_key(end.as_str()) {
                    return Err(invalid(format!(
                        "joint '{}' names link '{}', which the description does not have",
                        joint.name, end
                    )));
                }
            }
            if let Some(other) = parent_joint.insert(joint.child.link.as_str(), joint) {
                return Err(invalid(format!(
                    "link '{}' is the child of two joints ('{}' and '{}'); the description is \
                     not a tree",
                    joint.child.link, other.name, joint.name
                )));
            }
            child_joints
                .entry(joint.parent.link.as_str())
                .or_default()
                .push(joint);
        }
        check_no_cycle(robot, &parent_joint).map_err(invalid)?;
        Ok(Self {
            source,
            robot,
            links,
            parent_joint,
            child_joints,
        })
    }

    fn invalid(&self, reason: String) -> Error {
        Error::UrdfInvalid {
            path: self.source.to_string(),
            reason,
        }
    }

    fn unknown_link(&self, name: &str) -> Error {
        Error::UnknownLink {
            name: name.to_string(),
            known: list_names(self.robot.links.iter().map(|l| l.name.as_str())),
        }
    }

    fn existing(&self, name: &str) -> Result<String> {
        if self.links.contains_key(name) {
            Ok(name.to_string())
        } else {
            Err(self.unknown_link(name))
        }
    }

    /// The base: the chosen link, or the only root.
    fn base(&self, chosen: Option<&str>) -> Result<String> {
        if let Some(name) = chosen {
            return self.existing(name);
        }
        let roots: Vec<&str> = self
            .robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !self.parent_joint.contains_key(n))
            .collect();
        match roots.as_slice() {
            [root] => Ok(root.to_string()),
            _ => Err(self.invalid(format!(
                "expected one root link, found {}: {}",
                roots.len(),
                list_names(roots.iter().copied())
            ))),
        }
    }

    /// The tip: the chosen link, or the only leaf below `base`.
    fn tip(&self, chosen: Option<&str>, base: &str) -> Result<String> {
        if let Some(name) = chosen {
            return self.existing(name);
        }
        let leaves: Vec<&str> = self
            .robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !self.child_joints.contains_key(n))
            .filter(|n| self.path_to_base(n, base).is_some())
            .collect();
        match leaves.as_slice() {
            [leaf] => Ok(leaf.to_string()),
            _ => Err(self.invalid(format!(
                "the tree below '{base}' has {} leaves ({}); choose the tip link",
                leaves.len(),
                list_names(leaves.iter().copied())
            ))),
        }
    }

    /// The joints from `link` up to `base`, tip first; `None` if `link` is not below `base`.
    fn path_to_base(&self, link: &str, base: &str) -> Option<Vec<&'a urdf_rs::Joint>> {
        let mut path = Vec::new();
        let mut current = link;
        while current != base {
            let joint = *self.parent_joint.get(current)?;
            path.push(joint);
            current = joint.parent.link.as_str();
            if path.len() > self.parent_joint.len() {
                return None; // a cycle: the description is not a tree
            }
        }
        Some(path)
    }
}

fn from_urdf_str_at(
    text: &str,
    source: &str,
    dir: &Path,
    options: &UrdfOptions,
) -> Result<RobotModel> {
    let robot = parse(text, source)?;
    let tree = Tree::new(&robot, source)?;
    let base = tree.base(options.base_link.as_deref())?;
    let tip = tree.tip(options.tip_link.as_deref(), &base)?;
    let mut chain = tree.path_to_base(&tip, &base).ok_or_else(|| {
        tree.invalid(format!(
            "link '{tip}' does not descend from base link '{base}'"
        ))
    })?;
    chain.reverse();
    let on_chain: HashSet<&str> = chain.iter().map(|j| j.name.as_str()).collect();

    let builder = Builder {
        tree: &tree,
        meshes: MeshResolver {
            urdf_dir: dir.to_path_buf(),
            package_paths: options.package_paths.clone(),
            mesh_root: options.mesh_root.clone(),
        },
        hull_points: std::cell::Cell::new(0),
        on_chain,
    };
    let mut links = vec![new_body(&base)];
    let mut joints = Vec::new();
    // `bodyMcurrent`: pose of the current chain link in the frame of the body it joins.
    let mut pending = Isometry3::identity();
    builder.add_link(
        links.last_mut().expect("the base was just pushed"),
        &base,
        &pending,
    )?;
    for joint in &chain {
        let origin = pose(
            &joint.origin,
            &format!("joint '{}' origin", joint.name),
            source,
        )?;
        match joint_kind(joint).map_err(|r| tree.invalid(r))? {
            None => pending *= origin,
            Some(kind) => {
                let axis = Vector3::from(joint.axis.xyz.0);
                if !axis.iter().all(|v| v.is_finite()) {
                    return Err(tree.invalid(format!(
                        "joint '{}': axis must be finite, got {axis:?}",
                        joint.name
                    )));
                }
                let axis = Unit::try_new(axis, 1e-12).ok_or_else(|| {
                    tree.invalid(format!("joint '{}': axis must not be zero", joint.name))
                })?;
                let limits = limits(joint, kind).map_err(|r| tree.invalid(r))?;
                joints.push(Joint {
                    name: joint.name.clone(),
                    kind,
                    origin: pending * origin,
                    axis,
                    limits,
                });
                links.push(new_body(&joint.child.link));
                pending = Isometry3::identity();
            }
        }
        builder.add_link(
            links.last_mut().expect("links start with the base"),
            &joint.child.link,
            &pending,
        )?;
    }
    if joints.is_empty() {
        return Err(tree.invalid(format!(
            "the chain from '{base}' to '{tip}' has no actuated joint"
        )));
    }
    for link in &mut links {
        link.update_bounding_sphere();
    }
    let end_effector = EndEffector {
        name: tip,
        link: links.len() - 1,
        offset: pending,
    };
    Ok(RobotModel {
        name: robot.name.clone(),
        joints,
        links,
        end_effector,
    })
}

fn new_body(name: &str) -> Link {
    Link {
        name: name.to_string(),
        merged_links: vec![],
        merged_link_frames: vec![],
        shapes: vec![],
        bounding_sphere: None,
    }
}

/// The motion of an off-chain joint held at its zero position, or at the nearest limit when 0
/// is outside them (identity for a fixed joint, or one whose axis is unusable).
fn held_at_rest(joint: &urdf_rs::Joint, kind: Option<JointKind>) -> Isometry3<f64> {
    let Some(kind) = kind else {
        return Isometry3::identity();
    };
    let Some(axis) = Unit::try_new(Vector3::from(joint.axis.xyz.0), 1e-12) else {
        return Isometry3::identity();
    };
    let (lower, upper) = (joint.limit.lower, joint.limit.upper);
    let q = if kind != JointKind::Continuous
        && lower.is_finite()
        && upper.is_finite()
        && lower <= upper
    {
        0.0_f64.clamp(lower, upper)
    } else {
        0.0
    };
    match kind {
        JointKind::Prismatic => Isometry3::translation(axis.x * q, axis.y * q, axis.z * q),
        JointKind::Revolute | JointKind::Continuous => Isometry3::rotation(axis.into_inner() * q),
    }
}

/// `None` for a fixed joint; an error naming the joint for a type we do not support.
fn joint_kind(joint: &urdf_rs::Joint) -> std::result::Result<Option<JointKind>, String> {
    let unsupported = |name: &str| {
        Err(format!(
            "joint '{}': type '{name}' is not supported (revolute, continuous, prismatic and \
             fixed are)",
            joint.name
        ))
    };
    match joint.joint_type {
        urdf_rs::JointType::Fixed => Ok(None),
        urdf_rs::JointType::Revolute => Ok(Some(JointKind::Revolute)),
        urdf_rs::JointType::Continuous => Ok(Some(JointKind::Continuous)),
        urdf_rs::JointType::Prismatic => Ok(Some(JointKind::Prismatic)),
        urdf_rs::JointType::Floating => unsupported("floating"),
        urdf_rs::JointType::Planar => unsupported("planar"),
        urdf_rs::JointType::Spherical => unsupported("spherical"),
    }
}

/// The model's limits of a joint from its `<limit>`.
///
/// # Behavior
/// A revolute or prismatic joint keeps the position limits its description gives, as
/// [`JointKind::Revolute`] defines it: URDF requires a `<limit>` for both and reads absent
/// `lower` and `upper` as 0, so `lower = upper = 0` is a joint held at 0, not an unlimited one
/// (a joint without position limits is `continuous`). A revolute or prismatic joint without a
/// `<limit>` (read as all zeros) is refused, as URDF has it. A continuous joint has no position
/// limits. A velocity
/// of 0 is read as none given (`+inf`): it is what an absent `<limit>` gives, and a joint that
/// may not move at all is written `fixed`.
fn limits(joint: &urdf_rs::Joint, kind: JointKind) -> std::result::Result<JointLimits, String> {
    let l = &joint.limit;
    if kind != JointKind::Continuous && *l == urdf_rs::JointLimit::default() {
        return Err(format!(
            "joint '{}': a {} joint needs a <limit> with lower, upper and velocity (URDF \
             requires it); a joint without position limits is type=\"continuous\"",
            joint.name,
            if kind == JointKind::Revolute {
                "revolute"
            } else {
                "prismatic"
            }
        ));
    }
    for (name, value) in [("lower", l.lower), ("upper", l.upper)] {
        if value.is_nan() {
            return Err(format!(
                "joint '{}': limit {name} must be a number, got NaN",
                joint.name
            ));
        }
    }
    if l.velocity.is_nan() || l.velocity < 0.0 {
        return Err(format!(
            "joint '{}': limit velocity must be positive (or 0 for none), got {}",
            joint.name,
            crate::error::short(l.velocity)
        ));
    }
    let velocity = if l.velocity > 0.0 {
        l.velocity
    } else {
        f64::INFINITY
    };
    let (lower, upper) = match kind {
        JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
        JointKind::Revolute | JointKind::Prismatic => (l.lower, l.upper),
    };
    if lower > upper {
        return Err(format!(
            "joint '{}': limits must satisfy lower <= upper, got lower {}, upper {}",
            joint.name,
            crate::error::short(lower),
            crate::error::short(upper)
        ));
    }
    Ok(JointLimits {
        lower,
        upper,
        velocity,
    })
}

fn pose(p: &urdf_rs::Pose, what: &str, source: &str) -> Result<Isometry3<f64>> {
    let xyz = p.xyz.0;
    let rpy = p.rpy.0;
    if xyz.iter().chain(rpy.iter()).any(|v| !v.is_finite()) {
        return Err(Error::UrdfInvalid {
            path: source.to_string(),
            reason: format!("{what} must be finite, got xyz {xyz:?} rpy {rpy:?}"),
        });
    }
    // URDF rpy: fixed-axis roll about x, then pitch about y, then yaw about z, that is
    // R = Rz(yaw) Ry(pitch) Rx(roll), which is what nalgebra's `from_euler_angles` builds.
    Ok(Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    ))
}

/// Finds mesh files named in a description, inside the mesh roots only.
struct MeshResolver {
    urdf_dir: PathBuf,
    package_paths: Vec<PathBuf>,
    /// [`UrdfOptions::mesh_root`].
    mesh_root: Option<PathBuf>,
}

impl MeshResolver {
    /// The file `filename` names, once it is known to lie inside the mesh roots.
    fn resolve(&self, filename: &str) -> Result<PathBuf> {
        let (candidate, package_folder) = self.locate(filename)?;
        let mut roots: Vec<&Path> = match &self.mesh_root {
            Some(root) => vec![root],
            None => std::iter::once(self.urdf_dir.as_path())
                .chain(self.package_paths.iter().map(PathBuf::as_path))
                .collect(),
        };
        if self.mesh_root.is_none() {
            roots.extend(package_folder.as_deref());
        }
        let outside = || Error::Mesh {
            path: filename.to_string(),
            reason: format!(
                "outside the mesh roots ({}); UrdfOptions::mesh_root widens them",
                roots
                    .iter()
                    .map(|r| r.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        // First by the path as written (nothing is opened for a path out of the roots), then
        // by the file it really is (a symbolic link may point elsewhere).
        let lexical = |p: &Path| std::path::absolute(p).map(|p| normalize(&p)).ok();
        let written = lexical(&candidate).ok_or_else(outside)?;
        if !roots
            .iter()
            .filter_map(|r| lexical(r))
            .any(|r| written.starts_with(r))
        {
            return Err(outside());
        }
        let real = std::fs::canonicalize(&written).map_err(|e| Error::Mesh {
            path: candidate.display().to_string(),
            reason: e.to_string(),
        })?;
        if !roots
            .iter()
            .filter_map(|r| std::fs::canonicalize(r).ok())
            .any(|r| real.starts_with(r))
        {
            return Err(outside());
        }
        Ok(real)
    }

    /// The path `filename` names, and for `package://` the package's folder.
    fn locate(&self, filename: &str) -> Result<(PathBuf, Option<PathBuf>)> {
        if let Some(rest) = filename.strip_prefix("package://") {
            let (package, relative) = rest.split_once('/').unwrap_or((rest, ""));
            let mut candidates: Vec<PathBuf> =
                self.package_paths.iter().map(|p| p.join(package)).collect();
            // Descriptions often live inside their package: try the URDF's folder and parents,
            // both as the folder holding the package and as the package itself.
            for ancestor in self.urdf_dir.ancestors() {
                candidates.push(ancestor.join(package));
                if ancestor.file_name().is_some_and(|n| n == package) {
                    candidates.push(ancestor.to_path_buf());
                }
            }
            return candidates
                .into_iter()
                .find(|c| c.join(relative).is_file())
                .map(|folder| (folder.join(relative), Some(folder)))
                .ok_or_else(|| Error::Mesh {
                    path: filename.to_string(),
                    reason: format!(
                        "package '{package}' with '{relative}' not found in the package paths \
                         [{}] nor in or above the description's folder {}",
                        self.package_paths
                            .iter()
                            .map(|p| p.display().to_string())
                            .collect::<Vec<_>>()
                            .join(", "),
                        self.urdf_dir.display()
                    ),
                });
        }
        let relative = filename.strip_prefix("file://").unwrap_or(filename);
        Ok((self.urdf_dir.join(relative), None))
    }
}

/// `path` with `.` and `..` resolved by name (no file is consulted).
fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for component in path.components() {
        match component {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

/// Builds the bodies of the chain from the description.
struct Builder<'a> {
    tree: &'a Tree<'a>,
    meshes: MeshResolver,
    /// Names of the joints on the base–tip path.
    on_chain: HashSet<&'a str>,
    /// Distinct mesh vertices hulled so far, against [`MAX_MODEL_HULL_POINTS`].
    hull_points: std::cell::Cell<usize>,
}

impl Builder<'_> {
    /// Adds description link `name`, whose pose in the body is `body_m_link`, to `body`, then
    /// every link fixed to it off the chain.
    fn add_link(&self, body: &mut Link, name: &str, body_m_link: &Isometry3<f64>) -> Result<()> {
        let link = self.tree.links[name];
        body.merged_links.push(link.name.clone());
        body.merged_link_frames.push(*body_m_link);
        for (index, collision) in link.collision.iter().enumerate() {
            let what = format!("link '{}' collision {index}", link.name);
            let origin = pose(
                &collision.origin,
                &format!("{what} origin"),
                self.tree.source,
            )?;
            let (shapes, shape_m_parry) = self.shapes(&collision.geometry, &what)?;
            for shape in shapes {
                body.shapes.push(CollisionShape::new(
                    shape,
                    body_m_link * origin * shape_m_parry,
                    link.name.clone(),
                ));
            }
        }
        let off_chain = self
            .tree
            .child_joints
            .get(name)
            .into_iter()
            .flatten()
            .filter(|j| !self.on_chain.contains(j.name.as_str()));
        for joint in off_chain {
            let Ok(kind) = joint_kind(joint) else {
                continue; // floating, planar, spherical: not modelled
            };
            let origin = pose(
                &joint.origin,
                &format!("joint '{}' origin", joint.name),
                self.tree.source,
            )?;
            self.add_link(
                body,
                &joint.child.link,
                &(body_m_link * origin * held_at_rest(joint, kind)),
            )?;
        }
        Ok(())
    }

    /// The parry shapes of a URDF geometry (one, or one per convex piece of a mesh) and their
    /// pose in the geometry's frame.
    fn shapes(
        &self,
        geometry: &urdf_rs::Geometry,
        what: &str,
    ) -> Result<(Vec<SharedShape>, Isometry3<f64>)> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(self
                    .tree
                    .invalid(format!("{what}: {name} must be positive, got {v}")))
            }
        };
        let identity = Isometry3::identity();
        let (shape, frame) = match geometry {
            urdf_rs::Geometry::Sphere { radius } => (
                SharedShape::ball(positive("sphere radius", *radius)?),
                identity,
            ),
            urdf_rs::Geometry::Box { size } => {
                let s = size.0;
                let shape = SharedShape::cuboid(
                    positive("box size x", s[0])? / 2.0,
                    positive("box size y", s[1])? / 2.0,
                    positive("box size z", s[2])? / 2.0,
                );
                (shape, identity)
            }
            // parry's cylinder stands along its y axis, URDF's along z: turn y onto z.
            urdf_rs::Geometry::Cylinder { radius, length } => (
                SharedShape::cylinder(
                    positive("cylinder length", *length)? / 2.0,
                    positive("cylinder radius", *radius)?,
                ),
                Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2),
            ),
            // `length` is the capsule's cylindrical part, between the centres of its caps.
            urdf_rs::Geometry::Capsule { radius, length } => (
                SharedShape::capsule_z(
                    positive("capsule length", *length)? / 2.0,
                    positive("capsule radius", *radius)?,
                ),
                identity,
            ),
            urdf_rs::Geometry::Mesh { filename, scale } => {
                return Ok((self.mesh_hulls(filename, scale.as_ref(), what)?, identity));
            }
        };
        Ok((vec![shape], frame))
    }

    /// The convex hulls of a scaled mesh: one per piece ([`mesh::read_pieces`]: an OBJ's
    /// objects or groups, an STL's connected components), so the envelope follows a mesh made of
    /// several convex parts.
    ///
    /// # Behavior
    /// Pieces whose points span no volume (a flat plate, a lone triangle) are hulled together;
    /// should those together span none either, or should the mesh have more than
    /// [`MAX_MESH_PIECES`] pieces, the mesh becomes the one hull of all its vertices. Each way
    /// every vertex of the mesh lies in a hull.
    fn mesh_hulls(
        &self,
        filename: &str,
        scale: Option<&urdf_rs::Vec3>,
        what: &str,
    ) -> Result<Vec<SharedShape>> {
        let context = |e: Error| match e {
            Error::Mesh { path, reason } => Error::Mesh {
                path,
                reason: format!("{reason} ({what}, '{filename}' in {})", self.tree.source),
            },
            other => other,
        };
        let path = self.meshes.resolve(filename).map_err(context)?;
        let fail = |reason: String| {
            context(Error::Mesh {
                path: path.display().to_string(),
                reason,
            })
        };
        let scale = scale.map_or([1.0; 3], |s| s.0);
        if scale.iter().any(|s| !s.is_finite() || *s == 0.0) {
            return Err(fail(format!(
                "scale must be finite and non-zero, got {scale:?}"
            )));
        }
        let pieces = mesh::read_pieces(&path).map_err(context)?;
        let scaled = |points: &[Point3<f64>]| -> Vec<Point3<f64>> {
            points
                .iter()
                .map(|p| Point3::new(p.x * scale[0], p.y * scale[1], p.z * scale[2]))
                .collect()
        };
        let mut distinct: Vec<Point3<f64>> = pieces.iter().flatten().copied().collect();
        sort_and_dedup(&mut distinct);
        if distinct.len() > MAX_HULL_POINTS {
            return Err(fail(format!(
                "{} distinct vertices; at most {MAX_HULL_POINTS} are hulled",
                distinct.len()
            )));
        }
        let hulled = self.hull_points.get() + distinct.len();
        if hulled > MAX_MODEL_HULL_POINTS {
            return Err(fail(format!(
                "the model's meshes have more than {MAX_MODEL_HULL_POINTS} distinct vertices \
                 together; at most {MAX_MODEL_HULL_POINTS} are hulled"
            )));
        }
        self.hull_points.set(hulled);
        let no_volume = || fail("its vertices span no volume (no convex hull)".to_string());
        let whole = || -> Result<Vec<SharedShape>> {
            let all: Vec<Point3<f64>> = pieces.iter().flatten().copied().collect();
            Ok(vec![hull(scaled(&all)).ok_or_else(no_volume)?])
        };
        if pieces.len() == 1 || pieces.len() > MAX_MESH_PIECES {
            return whole();
        }
        let mut hulls = Vec::with_capacity(pieces.len());
        let mut flat: Vec<Point3<f64>> = Vec::new();
        for piece in &pieces {
            match hull(scaled(piece)) {
                Some(h) => hulls.push(h),
                None => flat.extend(scaled(piece)),
            }
        }
        if !flat.is_empty() {
            match hull(flat) {
                Some(h) => hulls.push(h),
                None => return whole(),
            }
        }
        Ok(hulls)
    }
}
