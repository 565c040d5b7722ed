//! Every conversion from URDF to the robot model lives here.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use parry3d_f64::shape::SharedShape;

use crate::error::{Error, Result};
use crate::mesh;
use crate::model::{CollisionShape, EndEffector, Joint, JointKind, JointLimits, Link, RobotModel};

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
}

impl RobotModel {
    /// Reads a URDF file and builds the serial chain from the base to the tip.
    ///
    /// # Behavior
    /// Fixed joints are folded into their parent link (their child's shapes join that link; a
    /// fixed chain at the tip becomes the end-effector offset). Links off the base–tip path are
    /// left out. Meshes (STL, OBJ) are read relative to the URDF, scaled, and reduced to their
    /// convex hull.
    ///
    /// # Errors
    /// [`Error::UrdfRead`] for a missing or malformed file, [`Error::UrdfInvalid`] for a
    /// description that is not a usable chain (unsupported joint type, zero axis, unknown or
    /// ambiguous tip, inverted limits), [`Error::Mesh`] for an unreadable mesh,
    /// [`Error::UnknownLink`] for a base or tip that does not exist.
    pub fn from_urdf_file(path: impl AsRef<Path>, options: &UrdfOptions) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::UrdfRead {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        from_urdf_str_at(&text, &path.display().to_string(), dir, options)
    }

    /// Builds a model from URDF text; relative mesh paths resolve against `base_dir`.
    ///
    /// # Errors
    /// As [`RobotModel::from_urdf_file`].
    pub fn from_urdf_str(text: &str, base_dir: &Path, options: &UrdfOptions) -> Result<Self> {
        from_urdf_str_at(text, "<urdf text>", base_dir, options)
    }
}

fn from_urdf_str_at(
    text: &str,
    source: &str,
    dir: &Path,
    options: &UrdfOptions,
) -> Result<RobotModel> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| Error::UrdfRead {
        path: source.to_string(),
        reason: e.to_string(),
    })?;
    let invalid = |reason: String| Error::UrdfInvalid {
        path: source.to_string(),
        reason,
    };
    if robot.links.is_empty() {
        return Err(invalid("the description has no link".into()));
    }
    let links_by_name: HashMap<&str, &urdf_rs::Link> =
        robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    for joint in &robot.joints {
        for end in [&joint.parent.link, &joint.child.link] {
            if !links_by_name.contains_key(end.as_str()) {
                return Err(invalid(format!(
                    "joint '{}' names link '{}', which the description does not have",
                    joint.name, end
                )));
            }
        }
    }
    let parent_joint: HashMap<&str, &urdf_rs::Joint> = robot
        .joints
        .iter()
        .map(|j| (j.child.link.as_str(), j))
        .collect();
    let unknown_link = |name: &str| Error::UnknownLink {
        name: name.to_string(),
        known: robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .collect::<Vec<_>>()
            .join(", "),
    };

    let base = match &options.base_link {
        Some(name) => {
            if !links_by_name.contains_key(name.as_str()) {
                return Err(unknown_link(name));
            }
            name.clone()
        }
        None => {
            let roots: Vec<&str> = robot
                .links
                .iter()
                .map(|l| l.name.as_str())
                .filter(|n| !parent_joint.contains_key(n))
                .collect();
            match roots.as_slice() {
                [root] => root.to_string(),
                _ => {
                    return Err(invalid(format!(
                        "expected one root link, found {}: {}",
                        roots.len(),
                        roots.join(", ")
                    )))
                }
            }
        }
    };

    let tip = match &options.tip_link {
        Some(name) => {
            if !links_by_name.contains_key(name.as_str()) {
                return Err(unknown_link(name));
            }
            name.clone()
        }
        None => {
            let leaves: Vec<&str> = robot
                .links
                .iter()
                .map(|l| l.name.as_str())
                .filter(|n| !robot.joints.iter().any(|j| j.parent.link == *n))
                .filter(|n| path_to_base(n, &base, &parent_joint).is_some())
                .collect();
            match leaves.as_slice() {
                [leaf] => leaf.to_string(),
                _ => {
                    return Err(invalid(format!(
                        "the chain from '{base}' has {} leaves ({}); choose the tip link",
                        leaves.len(),
                        leaves.join(", ")
                    )))
                }
            }
        }
    };

    let chain = path_to_base(&tip, &base, &parent_joint).ok_or_else(|| {
        invalid(format!(
            "link '{tip}' does not descend from base link '{base}'"
        ))
    })?;

    let mesh_resolver = MeshResolver {
        urdf_dir: dir.to_path_buf(),
        package_paths: options.package_paths.clone(),
    };
    let mut links = vec![Link {
        name: base.clone(),
        merged_links: vec![],
        shapes: vec![],
        bounding_sphere: None,
    }];
    let mut joints = Vec::new();
    // `linkMcurrent`: pose of the current description link in the frame of the body it joins.
    let mut pending = Isometry3::identity();
    add_description_link(
        links.last_mut().expect("base link was just pushed"),
        links_by_name[base.as_str()],
        &pending,
        &mesh_resolver,
    )?;
    for joint in chain.iter().rev() {
        let origin = pose(
            &joint.origin,
            &format!("joint '{}' origin", joint.name),
            source,
        )?;
        let child = links_by_name[joint.child.link.as_str()];
        let kind = match joint.joint_type {
            urdf_rs::JointType::Fixed => None,
            urdf_rs::JointType::Revolute => Some(JointKind::Revolute),
            urdf_rs::JointType::Continuous => Some(JointKind::Continuous),
            urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
            ref other => {
                return Err(invalid(format!(
                    "joint '{}': type {:?} is not supported (revolute, continuous, prismatic \
                     and fixed are)",
                    joint.name, other
                )))
            }
        };
        match kind {
            None => {
                pending *= origin;
            }
            Some(kind) => {
                let axis = Vector3::from(joint.axis.xyz.0);
                let axis = Unit::try_new(axis, 1e-12).ok_or_else(|| {
                    invalid(format!("joint '{}': axis must not be zero", joint.name))
                })?;
                let limits = limits(joint, kind).map_err(invalid)?;
                joints.push(Joint {
                    name: joint.name.clone(),
                    kind,
                    origin: pending * origin,
                    axis,
                    limits,
                });
                links.push(Link {
                    name: child.name.clone(),
                    merged_links: vec![],
                    shapes: vec![],
                    bounding_sphere: None,
                });
                pending = Isometry3::identity();
            }
        }
        add_description_link(
            links.last_mut().expect("links start with the base"),
            child,
            &pending,
            &mesh_resolver,
        )?;
    }
    if joints.is_empty() {
        return Err(invalid(format!(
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

/// The joints from `link` up to `base`, tip first; `None` if `link` is not below `base`.
fn path_to_base<'a>(
    link: &str,
    base: &str,
    parent_joint: &HashMap<&str, &'a urdf_rs::Joint>,
) -> Option<Vec<&'a urdf_rs::Joint>> {
    let mut path = Vec::new();
    let mut current = link.to_string();
    while current != base {
        let joint = parent_joint.get(current.as_str())?;
        path.push(*joint);
        current = joint.parent.link.clone();
        if path.len() > parent_joint.len() {
            return None; // a cycle; the description is not a tree
        }
    }
    Some(path)
}

fn limits(joint: &urdf_rs::Joint, kind: JointKind) -> std::result::Result<JointLimits, String> {
    let l = &joint.limit;
    let velocity = if l.velocity > 0.0 {
        l.velocity
    } else {
        f64::INFINITY
    };
    let (lower, upper) = match kind {
        JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
        // URDF before 1.2 writes 0..0 for an absent limit on revolute/prismatic joints.
        _ if l.lower == 0.0 && l.upper == 0.0 => (f64::NEG_INFINITY, f64::INFINITY),
        _ => (l.lower, l.upper),
    };
    if lower.is_nan() || upper.is_nan() || velocity.is_nan() || lower > upper {
        return Err(format!(
            "joint '{}': limits must satisfy lower <= upper, got lower {lower}, upper {upper}",
            joint.name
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
            reason: format!("{what} must be finite"),
        });
    }
    // URDF rpy: fixed-axis roll about x, then pitch about y, then yaw about z.
    Ok(Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    ))
}

struct MeshResolver {
    urdf_dir: PathBuf,
    package_paths: Vec<PathBuf>,
}

impl MeshResolver {
    fn resolve(&self, filename: &str) -> Result<PathBuf> {
        if let Some(rest) = filename.strip_prefix("package://") {
            let (package, relative) = rest.split_once('/').unwrap_or((rest, ""));
            let mut candidates: Vec<PathBuf> = self
                .package_paths
                .iter()
                .map(|p| p.join(package).join(relative))
                .collect();
            // Descriptions often live inside their package: try the URDF's folder and parents.
            for ancestor in self.urdf_dir.ancestors() {
                candidates.push(ancestor.join(package).join(relative));
                if ancestor.file_name().is_some_and(|n| n == package) {
                    candidates.push(ancestor.join(relative));
                }
            }
            return candidates
                .into_iter()
                .find(|c| c.is_file())
                .ok_or_else(|| Error::Mesh {
                    path: filename.to_string(),
                    reason: format!(
                        "package '{package}' not found in the package paths ({}) or above the \
                         description's folder",
                        self.package_paths
                            .iter()
                            .map(|p| p.display().to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                });
        }
        let relative = filename.strip_prefix("file://").unwrap_or(filename);
        Ok(self.urdf_dir.join(relative))
    }
}

/// Adds the collision shapes of description link `link`, whose pose in the body is `body_m_link`.
fn add_description_link(
    body: &mut Link,
    link: &urdf_rs::Link,
    body_m_link: &Isometry3<f64>,
    meshes: &MeshResolver,
) -> Result<()> {
    body.merged_links.push(link.name.clone());
    for (index, collision) in link.collision.iter().enumerate() {
        let what = format!("link '{}' collision {index}", link.name);
        let origin = pose(&collision.origin, &what, &link.name)?;
        let invalid_size = |reason: String| Error::UrdfInvalid {
            path: link.name.clone(),
            reason: format!("{what}: {reason}"),
        };
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(invalid_size(format!("{name} must be positive, got {v}")))
            }
        };
        let shape = match &collision.geometry {
            urdf_rs::Geometry::Sphere { radius } => SharedShape::ball(positive("radius", *radius)?),
            urdf_rs::Geometry::Box { size } => {
                let s = size.0;
                SharedShape::cuboid(
                    positive("size x", s[0])? / 2.0,
                    positive("size y", s[1])? / 2.0,
                    positive("size z", s[2])? / 2.0,
                )
            }
            // URDF cylinders and capsules stand along their local z axis.
            urdf_rs::Geometry::Cylinder { radius, length } => {
                let cylinder = SharedShape::cylinder(
                    positive("length", *length)? / 2.0,
                    positive("radius", *radius)?,
                );
                with_z_up(cylinder, &origin, body_m_link, &link.name, body)?;
                continue;
            }
            urdf_rs::Geometry::Capsule { radius, length } => SharedShape::capsule_z(
                positive("length", *length)? / 2.0,
                positive("radius", *radius)?,
            ),
            urdf_rs::Geometry::Mesh { filename, scale } => {
                let path = meshes.resolve(filename)?;
                let scale = scale.as_ref().map_or([1.0; 3], |s| s.0);
                let points = mesh::read_vertices(&path)?;
                let scaled: Vec<Point3<f64>> = points
                    .iter()
                    .map(|p| Point3::new(p.x * scale[0], p.y * scale[1], p.z * scale[2]))
                    .collect();
                SharedShape::convex_hull(&scaled).ok_or_else(|| Error::Mesh {
                    path: path.display().to_string(),
                    reason: "its vertices span no volume (no convex hull)".into(),
                })?
            }
        };
        body.shapes.push(CollisionShape {
            shape,
            pose: body_m_link * origin,
            source_link: link.name.clone(),
        });
    }
    Ok(())
}

/// parry's cylinder stands along y; URDF's along z. Rotate it into place.
fn with_z_up(
    shape: SharedShape,
    origin: &Isometry3<f64>,
    body_m_link: &Isometry3<f64>,
    link_name: &str,
    body: &mut Link,
) -> Result<()> {
    let y_to_z = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
    body.shapes.push(CollisionShape {
        shape,
        pose: body_m_link * origin * Isometry3::from_parts(Translation3::identity(), y_to_z),
        source_link: link_name.to_string(),
    });
    Ok(())
}
