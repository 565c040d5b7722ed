//! Forward kinematics and geometric Jacobians, all in the world frame (the base link's frame).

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
    /// # Errors
    /// [`Error::WrongLength`] or [`Error::InvalidInput`] naming `q` when `q` does not have one
    /// finite value per joint; `data` is then left as it was.
    pub fn forward_kinematics(&self, q: &[f64], data: &mut KinematicsData) -> Result<()> {
        self.check_joint_positions(q)?;
        if data.link_poses.len() != self.links.len() {
            *data = KinematicsData::new(self);
        }
        let mut pose = Isometry3::identity();
        data.link_poses[0] = pose;
        for (i, (joint, &qi)) in self.joints.iter().zip(q).enumerate() {
            let joint_frame = pose * joint.origin;
            let axis = joint_frame.rotation * joint.axis.into_inner();
            data.joint_origins[i] = Point3::from(joint_frame.translation.vector);
            data.joint_axes[i] = axis;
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
            data.link_poses[i + 1] = pose;
        }
        data.end_effector_pose = data.link_poses[self.end_effector.link] * self.end_effector.offset;
        Ok(())
    }

    /// Writes into `out` (3 × n) the linear geometric Jacobian of the point `point` (world
    /// coordinates) taken as fixed to link `link`: `pdot = J qdot`, world frame.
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
        self.check_link(link)?;
        self.check_data(data)?;
        crate::error::ensure_all_finite("point", point.coords.as_slice())?;
        if out.ncols() != self.dof() {
            *out = Matrix3xX::zeros(self.dof());
        }
        let columns = out.as_mut_slice();
        columns.fill(0.0);
        for (j, column) in columns.chunks_exact_mut(3).enumerate().take(link) {
            let axis = data.joint_axes[j];
            let linear = match self.joints[j].kind {
                JointKind::Revolute | JointKind::Continuous => {
                    axis.cross(&(point - data.joint_origins[j]))
                }
                JointKind::Prismatic => axis,
            };
            column.copy_from_slice(linear.as_slice());
        }
        Ok(())
    }

    /// Column `j` of [`RobotModel::linear_jacobian`] for `point` on a link that joint `j` moves
    /// (`j` below the link's index), without the checks: for callers that got the link and a
    /// finite point from this model and `data`.
    #[inline]
    pub(crate) fn linear_jacobian_column(
        &self,
        data: &KinematicsData,
        j: usize,
        point: &Point3<f64>,
    ) -> Vector3<f64> {
        let axis = data.joint_axes[j];
        match self.joints[j].kind {
            JointKind::Revolute | JointKind::Continuous => {
                axis.cross(&(point - data.joint_origins[j]))
            }
            JointKind::Prismatic => axis,
        }
    }

    /// Writes into `out` (6 × n) the full geometric Jacobian of `point` on `link` in the world
    /// frame: linear rows first, then angular (`[pdot; omega] = J qdot`).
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
        self.check_link(link)?;
        self.check_data(data)?;
        crate::error::ensure_all_finite("point", point.coords.as_slice())?;
        if out.ncols() != self.dof() {
            *out = Matrix6xX::zeros(self.dof());
        }
        // Column-major storage: column j is `columns[6 j .. 6 j + 6]`, linear rows first.
        let columns = out.as_mut_slice();
        columns.fill(0.0);
        for (j, column) in columns.chunks_exact_mut(6).enumerate().take(link) {
            let axis = data.joint_axes[j];
            let (linear, angular) = match self.joints[j].kind {
                JointKind::Revolute | JointKind::Continuous => {
                    (axis.cross(&(point - data.joint_origins[j])), axis)
                }
                JointKind::Prismatic => (axis, Vector3::zeros()),
            };
            column[..3].copy_from_slice(linear.as_slice());
            column[3..].copy_from_slice(angular.as_slice());
        }
        Ok(())
    }

    /// The linear Jacobian of the end-effector position (3 × n), world frame.
    pub fn end_effector_jacobian(&self, data: &KinematicsData, out: &mut Matrix3xX<f64>) {
        let point = data.end_effector_position();
        // The end-effector link is in range by construction, so this cannot fail; should a
        // hand-built model break that, `out` is left zero rather than panicking.
        if self
            .linear_jacobian(data, self.end_effector.link, &point, out)
            .is_err()
        {
            out.fill(0.0);
        }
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

    /// Checks that `data` was sized for this model (by [`KinematicsData::new`]).
    fn check_data(&self, data: &KinematicsData) -> Result<()> {
        if data.joint_axes.len() == self.dof()
            && data.joint_origins.len() == self.dof()
            && data.link_poses.len() == self.links.len()
        {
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
