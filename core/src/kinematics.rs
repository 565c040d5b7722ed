//! Forward kinematics and geometric Jacobians.
//!
//! Poses are `worldMlink`, in the world frame (the base link's frame). Every Jacobian here is
//! what pinocchio calls `LOCAL_WORLD_ALIGNED` and PyBullet's `calculateJacobian` returns: the
//! velocity of a point fixed to a link (linear rows, then the link's angular velocity), both
//! expressed in the world frame's axes, `[pdot; omega] = J qdot`. It is not pinocchio's `WORLD`
//! Jacobian (the spatial velocity at the world origin) nor its `LOCAL` one (link axes).

use nalgebra::{Isometry3, Matrix3xX, Matrix6xX, Point3, Translation3, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::model::{JointKind, RobotModel};

/// Scratch data of one kinematic evaluation; owned by the caller, reused across calls.
#[derive(Debug, Clone)]
pub struct KinematicsData {
    /// `worldMlink` for every link, base first.
    pub link_poses: Vec<Isometry3<f64>>,
    /// World position of every joint's origin.
    pub joint_origins: Vec<Point3<f64>>,
    /// World direction (unit) of every joint's axis.
    pub joint_axes: Vec<Vector3<f64>>,
    /// `worldMee`: the end-effector frame.
    pub end_effector_pose: Isometry3<f64>,
}

impl KinematicsData {
    /// Scratch sized for `model`, at no particular configuration.
    pub fn new(model: &RobotModel) -> Self {
        Self {
            link_poses: vec![Isometry3::identity(); model.links.len()],
            joint_origins: vec![Point3::origin(); model.dof()],
            joint_axes: vec![Vector3::z(); model.dof()],
            end_effector_pose: Isometry3::identity(),
        }
    }

    /// World position of the end effector.
    pub fn end_effector_position(&self) -> Point3<f64> {
        Point3::from(self.end_effector_pose.translation.vector)
    }
}

impl RobotModel {
    /// Computes the world pose of every link, joint origin and axis, and the end effector at `q`.
    ///
    /// # Behavior
    /// `data` not sized for this model (by [`KinematicsData::new`]) is sized first.
    ///
    /// # Errors
    /// [`Error::WrongLength`] or [`Error::InvalidInput`] naming `q` when `q` does not have one
    /// finite value per joint; `data` is then left as it was.
    pub fn forward_kinematics(&self, q: &[f64], data: &mut KinematicsData) -> Result<()> {
        self.check_joint_positions(q)?;
        self.forward_kinematics_of_valid_q(q, data);
        Ok(())
    }

    /// [`RobotModel::forward_kinematics`] of a `q` that has passed
    /// [`RobotModel::check_joint_positions`] (the step checks its whole input first).
    pub(crate) fn forward_kinematics_of_valid_q(&self, q: &[f64], data: &mut KinematicsData) {
        if !self.sized_for(data) {
            *data = KinematicsData::new(self);
        }
        let mut pose = Isometry3::identity();
        let (base_pose, link_poses) = data.link_poses.split_at_mut(1);
        base_pose[0] = pose;
        // One pass over the joints and their outputs together: no index to check per joint.
        let outputs = link_poses
            .iter_mut()
            .zip(&mut data.joint_origins)
            .zip(&mut data.joint_axes);
        for ((joint, &qi), ((link_pose, joint_origin), joint_axis)) in
            self.joints.iter().zip(q).zip(outputs)
        {
            let joint_frame = pose * joint.origin;
            let axis = joint_frame.rotation * joint.axis.into_inner();
            *joint_origin = Point3::from(joint_frame.translation.vector);
            *joint_axis = axis;
            // The joint's motion acts on one part of the pose only: no full composition.
            pose = match joint.kind {
                JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                    joint_frame.translation,
                    joint_frame.rotation * UnitQuaternion::from_axis_angle(&joint.axis, qi),
                ),
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(joint_frame.translation.vector + axis * qi),
                    joint_frame.rotation,
                ),
            };
            *link_pose = pose;
        }
        data.end_effector_pose = data.link_poses[self.end_effector.link] * self.end_effector.offset;
    }

    /// Writes into `out` (3 × n) the linear geometric Jacobian of the point `point` (world
    /// coordinates) taken as fixed to link `link`: `pdot = J qdot`, in the world frame's axes
    /// (the linear rows of [`RobotModel::jacobian`], `LOCAL_WORLD_ALIGNED`).
    ///
    /// # Behavior
    /// Columns of joints that do not move `link` are zero. `data` must come from
    /// [`RobotModel::forward_kinematics`].
    ///
    /// # Errors
    /// [`Error::InvalidInput`] naming `link` when it is out of range, `point[i]` when a
    /// coordinate is not finite, or `data` when it was not sized for this model.
    pub fn linear_jacobian(
        &self,
        data: &KinematicsData,
        link: usize,
        point: &Point3<f64>,
        out: &mut Matrix3xX<f64>,
    ) -> Result<()> {
        self.check_jacobian_inputs(data, link, point)?;
        if out.ncols() != self.dof() {
            *out = Matrix3xX::zeros(self.dof());
        }
        // Column-major storage: column j is `columns[3 j .. 3 j + 3]`. The joints past the link
        // do not move it: only their columns are zeroed.
        let (moved, unmoved) = out.as_mut_slice().split_at_mut(3 * link.min(self.dof()));
        unmoved.fill(0.0);
        for (column, joint_column) in moved
            .chunks_exact_mut(3)
            .zip(self.jacobian_columns(data, point))
        {
            column.copy_from_slice(&joint_column[..3]);
        }
        Ok(())
    }

    /// Column `j` of the Jacobian of `point` (world coordinates) fixed to a link that joint `j`
    /// moves (`j` below the link's index), world frame's axes, in the order of a column of
    /// [`RobotModel::jacobian`] (linear x, y, z, then angular x, y, z, as
    /// [`crate::Twist::component`] counts them): `(a_j × (point - o_j), a_j)` for a revolute
    /// or continuous joint of world axis `a_j` through `o_j`, `(a_j, 0)` for a prismatic one.
    ///
    /// The one place the Jacobian's columns are written; unchecked, for callers that got the
    /// link and a finite point from this model and `data`.
    #[inline]
    pub(crate) fn jacobian_column(
        &self,
        data: &KinematicsData,
        j: usize,
        point: &Point3<f64>,
    ) -> [f64; 6] {
        jacobian_column(
            self.joints[j].kind,
            &data.joint_axes[j],
            &data.joint_origins[j],
            point,
        )
    }

    /// Each joint's axis as a line in Plücker coordinates `(d_j, m_j)` into `out` (cleared
    /// first): `(a_j, o_j × a_j)` for a revolute or continuous joint, `(0, a_j)` for a prismatic
    /// one. The distance rate of a unit normal `n` at `point` per velocity of joint `j` is then
    /// `n · J_j = d_j · (point × n) + m_j · n`: [`RobotModel::jacobian_column`]'s linear part
    /// dotted with `n`, rearranged (`n · (a × (p - o)) = a · (p × n) + n · (o × a)`) so that a
    /// row of many joints costs one cross product and two dot products per joint.
    pub(crate) fn joint_lines(
        &self,
        data: &KinematicsData,
        out: &mut Vec<(Vector3<f64>, Vector3<f64>)>,
    ) {
        out.clear();
        out.extend(
            self.joints
                .iter()
                .zip(&data.joint_axes)
                .zip(&data.joint_origins)
                .map(|((joint, axis), origin)| match joint.kind {
                    JointKind::Revolute | JointKind::Continuous => {
                        (*axis, origin.coords.cross(axis))
                    }
                    JointKind::Prismatic => (Vector3::zeros(), *axis),
                }),
        );
    }

    /// Every [`RobotModel::jacobian_column`] of `point`, joint by joint (take the joints below
    /// the link): one pass over the joints without an index per column.
    #[inline]
    pub(crate) fn jacobian_columns<'a>(
        &'a self,
        data: &'a KinematicsData,
        point: &'a Point3<f64>,
    ) -> impl Iterator<Item = [f64; 6]> + 'a {
        self.joints
            .iter()
            .zip(&data.joint_axes)
            .zip(&data.joint_origins)
            .map(move |((joint, axis), origin)| jacobian_column(joint.kind, axis, origin, point))
    }

    /// The linear part of [`RobotModel::jacobian_column`].
    #[inline]
    pub(crate) fn linear_jacobian_column(
        &self,
        data: &KinematicsData,
        j: usize,
        point: &Point3<f64>,
    ) -> Vector3<f64> {
        let column = self.jacobian_column(data, j, point);
        Vector3::new(column[0], column[1], column[2])
    }

    /// Writes into `out` (6 × n) the full geometric Jacobian of `point` (world coordinates)
    /// taken as fixed to `link`: linear rows first, then angular (`[pdot; omega] = J qdot`),
    /// both in the world frame's axes. This is pinocchio's `LOCAL_WORLD_ALIGNED` frame at
    /// `point`, and what PyBullet's `calculateJacobian` gives.
    ///
    /// # Behavior
    /// Columns of joints that do not move `link` are zero. `data` must come from
    /// [`RobotModel::forward_kinematics`].
    ///
    /// # Errors
    /// [`Error::InvalidInput`] naming `link` when it is out of range, `point[i]` when a
    /// coordinate is not finite, or `data` when it was not sized for this model.
    pub fn jacobian(
        &self,
        data: &KinematicsData,
        link: usize,
        point: &Point3<f64>,
        out: &mut Matrix6xX<f64>,
    ) -> Result<()> {
        self.check_jacobian_inputs(data, link, point)?;
        if out.ncols() != self.dof() {
            *out = Matrix6xX::zeros(self.dof());
        }
        // Column-major storage: column j is `columns[6 j .. 6 j + 6]`, linear rows first. The
        // joints past the link do not move it: only their columns are zeroed.
        let (moved, unmoved) = out.as_mut_slice().split_at_mut(6 * link.min(self.dof()));
        unmoved.fill(0.0);
        for (column, joint_column) in moved
            .chunks_exact_mut(6)
            .zip(self.jacobian_columns(data, point))
        {
            column.copy_from_slice(&joint_column);
        }
        Ok(())
    }

    /// The linear Jacobian of the end-effector position (3 × n), world frame's axes.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] naming `data` when it was not sized for this model, or
    /// `end_effector.link` when a hand-built model's end-effector link is out of range, or
    /// `end_effector` when its position in `data` is not finite.
    pub fn end_effector_linear_jacobian(
        &self,
        data: &KinematicsData,
        out: &mut Matrix3xX<f64>,
    ) -> Result<()> {
        let link = self.end_effector.link;
        if link >= self.links.len() {
            return Err(Error::invalid(
                ("end_effector", "link"),
                format!(
                    "index {link} is out of range; the model has {} links",
                    self.links.len()
                ),
            ));
        }
        let point = data.end_effector_position();
        crate::error::ensure_all_finite("end_effector", point.coords.as_slice())?;
        self.linear_jacobian(data, link, &point, out)
    }

    /// `worldMlink`: the world frame of the description link `name` (a body's own link or one
    /// folded into it through fixed joints), at the configuration of `data`.
    ///
    /// # Behavior
    /// `data` must come from [`RobotModel::forward_kinematics`].
    ///
    /// # Errors
    /// [`Error::UnknownLink`], listing the known names.
    pub fn link_frame(&self, name: &str, data: &KinematicsData) -> Result<Isometry3<f64>> {
        let (index, body_m_link) = self.description_link(name)?;
        self.check_link(index)?;
        let world_m_body = data.link_poses.get(index).ok_or_else(|| {
            Error::invalid("data", "kinematics data does not match the model's links")
        })?;
        Ok(world_m_body * body_m_link)
    }

    /// The checks shared by every Jacobian: `link` in range, `data` sized for the model, a
    /// finite `point`.
    #[inline]
    fn check_jacobian_inputs(
        &self,
        data: &KinematicsData,
        link: usize,
        point: &Point3<f64>,
    ) -> Result<()> {
        self.check_link(link)?;
        self.check_data(data)?;
        crate::error::ensure_all_finite("point", point.coords.as_slice())
    }

    /// Whether `data` was sized for this model (by [`KinematicsData::new`]).
    fn sized_for(&self, data: &KinematicsData) -> bool {
        data.joint_axes.len() == self.dof()
            && data.joint_origins.len() == self.dof()
            && data.link_poses.len() == self.links.len()
    }

    /// Checks that `data` was sized for this model (by [`KinematicsData::new`]).
    fn check_data(&self, data: &KinematicsData) -> Result<()> {
        if self.sized_for(data) {
            Ok(())
        } else {
            Err(Error::invalid(
                "data",
                format!(
                    "kinematics data is sized for {} joints, the model has {}",
                    data.joint_axes.len(),
                    self.dof()
                ),
            ))
        }
    }

    fn check_link(&self, link: usize) -> Result<()> {
        if link < self.links.len() {
            Ok(())
        } else {
            Err(Error::invalid(
                "link",
                format!(
                    "index {link} is out of range; the model has {} links",
                    self.links.len()
                ),
            ))
        }
    }
}

/// The column of a joint of `kind`, world axis `axis` through `origin`, for `point`: the one
/// formula of [`RobotModel::jacobian_column`].
///
/// Written as one array of six numbers: returned as two vectors, the prismatic branch's
/// zeros and copied axis made every column pass through the stack (FK + every link Jacobian of
/// the iiwa14: 5,120 instructions against 4,728).
#[inline]
fn jacobian_column(
    kind: JointKind,
    axis: &Vector3<f64>,
    origin: &Point3<f64>,
    point: &Point3<f64>,
) -> [f64; 6] {
    let [x, y, z] = [axis.x, axis.y, axis.z];
    match kind {
        JointKind::Revolute | JointKind::Continuous => {
            let linear = axis.cross(&(point - origin));
            [linear.x, linear.y, linear.z, x, y, z]
        }
        JointKind::Prismatic => [x, y, z, 0.0, 0.0, 0.0],
    }
}
