//! The robot descriptions the project ships, built into the library so that no file has to be
//! found at run time, and the step's defaults of the robots that have their own.

use std::path::Path;

use crate::error::Result;
use crate::model::RobotModel;
use crate::step::Params;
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

impl Params {
    /// The step's defaults for `model`: [`Params::default`], with the fields its robot changes
    /// where its description's robot name (`RobotModel::name`, from `<robot name="...">`) is
    /// one with defaults of its own (`docs/step.md`, section 0). The name under which a
    /// service serves the robot plays no part: a description loaded by path gets its robot's
    /// defaults wherever it is loaded from, and a renamed copy gets the common ones.
    ///
    /// # Example
    /// ```
    /// use linkavoid::{Params, RobotModel};
    /// // The project's iiwa14 keeps the report's defaults.
    /// assert_eq!(Params::for_robot(&RobotModel::iiwa14()?), Params::default());
    /// # Ok::<(), linkavoid::Error>(())
    /// ```
    pub fn for_robot(model: &RobotModel) -> Params {
        Params::for_robot_name(&model.name)
    }

    /// The step's defaults of the robot whose description is named `name` (its `<robot
    /// name="...">`): what [`Params::for_robot`] gives a model of that description, for a front
    /// that knows the name before it loads the model (the FMU's start values are written when
    /// it is packed).
    pub fn for_robot_name(name: &str) -> Params {
        let common = Params::default();
        match name {
            // PyBullet's panda (`franka_panda/panda.urdf`): its misses were mostly limit cycles
            // of 1-3 rad/s through inverses near `eps`, where their gain peaks at `1 / eps`. Of
            // the clutter replay's 300 problems, 266 goals reached and collision-free against
            // 255.
            "panda" => Params {
                singular_value_threshold: 0.1,
                damper_gain: 4.0,
                ..common
            },
            // PyBullet's xarm6 (`xarm/xarm6_robot.urdf`): of the clutter replay's 300
            // problems, 283 goals reached and collision-free at a 15 mm critical distance
            // against 272 at 20 mm.
            "xarm6" => Params {
                critical_distance: 0.015,
                ..common
            },
            _ => common,
        }
    }
}
