//! The robot descriptions the project ships, built into the library so that no file has to be
//! found at run time.

use std::path::Path;

use crate::error::Result;
use crate::model::RobotModel;
use crate::urdf::UrdfOptions;

/// The text of `urdf/iiwa14.urdf`: the KUKA LBR iiwa 14 R820 with a capsule envelope that
/// encloses its link meshes (`urdf/NOTES.md` gives the source of every number).
pub const IIWA14_URDF: &str = include_str!("../../urdf/iiwa14.urdf");

impl RobotModel {
    /// The shipped KUKA LBR iiwa 14 R820 (7 joints, base `iiwa_link_0`, end effector
    /// `iiwa_link_ee`).
    ///
    /// # Errors
    /// None in practice: the description is built in and tested; the `Result` is kept so a
    /// broken build of the description reports instead of panicking.
    pub fn iiwa14() -> Result<Self> {
        // Only primitive shapes: nothing is resolved against the folder.
        RobotModel::from_urdf_str(IIWA14_URDF, Path::new("."), &UrdfOptions::default())
    }
}
