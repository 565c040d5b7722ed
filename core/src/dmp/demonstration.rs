//! Demonstrations: time-stamped end-effector positions, and the velocities and accelerations a
//! fit derives from them.

use nalgebra::{Point3, Vector3};

use crate::error::{ensure_all_finite, Error, FieldPath, Result};

/// The fewest samples a demonstration may have. Five is the least that gives the three-point
/// derivative stencils of [`Demonstration::derivatives`] an interior point whose neighbours are
/// not both end points, and fewer samples cannot carry a shape worth generalising.
pub const MIN_DEMONSTRATION_SAMPLES: usize = 5;

/// One demonstrated end-effector path: positions in m (world frame) at times in s.
///
/// Times must increase strictly; they need not be evenly spaced nor start at zero (the fit
/// measures time from the first sample). Velocities and accelerations are derived from the
/// positions (see [`Demonstration::derivatives`]), so a demonstration should start and end at rest
/// for the DMP to reproduce it closely: eq. 1 starts a rollout with zero velocity and ends it
/// at rest at the goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    /// Sample times in s, strictly increasing.
    pub times: Vec<f64>,
    /// End-effector position at each time, m.
    pub positions: Vec<Point3<f64>>,
}

/// Velocities and accelerations of a demonstration at its sample times.
#[derive(Debug, Clone, PartialEq)]
pub struct Derivatives {
    /// First time derivative of the position, m/s.
    pub velocities: Vec<Vector3<f64>>,
    /// Second time derivative of the position, m/s².
    pub accelerations: Vec<Vector3<f64>>,
}

impl Demonstration {
    /// A demonstration from its times and positions (not yet checked; see
    /// [`Demonstration::validate`]).
    pub fn new(times: Vec<f64>, positions: Vec<Point3<f64>>) -> Self {
        Self { times, positions }
    }

    /// Duration from the first to the last sample, s (0 for an empty demonstration).
    pub fn duration(&self) -> f64 {
        match (self.times.first(), self.times.last()) {
            (Some(first), Some(last)) => last - first,
            _ => 0.0,
        }
    }

    /// Checks the demonstration, naming fields under `prefix` (`demonstration`,
    /// `demonstrations[2]`).
    ///
    /// # Errors
    /// - [`Error::WrongLength`] (`{prefix}.positions`) when there are not as many positions as
    ///   times;
    /// - [`Error::InvalidInput`] (`{prefix}.times`) for fewer than
    ///   [`MIN_DEMONSTRATION_SAMPLES`] samples;
    /// - [`Error::InvalidInput`] (`{prefix}.times[i]`, `{prefix}.positions[i][axis]`) for a
    ///   value that is not finite, or a time that does not increase on the one before.
    pub fn validate(&self, prefix: &FieldPath) -> Result<()> {
        let field = |name: &'static str| prefix.clone().field(name);
        if self.positions.len() != self.times.len() {
            return Err(Error::WrongLength {
                field: field("positions"),
                expected: self.times.len(),
                got: self.positions.len(),
            });
        }
        if self.times.len() < MIN_DEMONSTRATION_SAMPLES {
            return Err(Error::invalid(
                field("times"),
                format!(
                    "a demonstration needs at least {MIN_DEMONSTRATION_SAMPLES} samples, got {}",
                    self.times.len()
                ),
            ));
        }
        ensure_all_finite(|| field("times"), &self.times)?;
        for (i, pair) in self.times.windows(2).enumerate() {
            if pair[1] <= pair[0] {
                return Err(Error::invalid(
                    field("times").index(i + 1),
                    format!(
                        "times must increase strictly, got {} after {}",
                        pair[1], pair[0]
                    ),
                ));
            }
        }
        for (i, p) in self.positions.iter().enumerate() {
            ensure_all_finite(|| field("positions").index(i), p.coords.as_slice())?;
        }
        Ok(())
    }

    /// Velocities and accelerations at the sample times, from the positions.
    ///
    /// Each derivative is that of the parabola through three neighbouring samples (Lagrange
    /// interpolation on the uneven time grid): centred at interior samples, one-sided at the two
    /// ends. Both are exact for a path that is quadratic in time, second-order accurate for the
    /// velocity on any grid, and the acceleration is second-order accurate on an even grid.
    ///
    /// # Behavior
    /// Expects a demonstration that passed [`Demonstration::validate`]; with fewer than three
    /// samples it returns zeros rather than panicking.
    pub fn derivatives(&self) -> Derivatives {
        let n = self.times.len().min(self.positions.len());
        let mut velocities = vec![Vector3::zeros(); n];
        let mut accelerations = vec![Vector3::zeros(); n];
        if n < 3 {
            return Derivatives {
                velocities,
                accelerations,
            };
        }
        let t = &self.times;
        let y = &self.positions;
        // Weights of y[j-1], y[j], y[j+1] in the first derivative of the parabola through the
        // three, evaluated at times[j-1], times[j] or times[j+1] (`at` = -1, 0, 1).
        let first = |j: usize, at: i32| -> Vector3<f64> {
            let h1 = t[j] - t[j - 1];
            let h2 = t[j + 1] - t[j];
            let (a, b, c) = match at {
                -1 => (
                    -(2.0 * h1 + h2) / (h1 * (h1 + h2)),
                    (h1 + h2) / (h1 * h2),
                    -h1 / (h2 * (h1 + h2)),
                ),
                0 => (
                    -h2 / (h1 * (h1 + h2)),
                    (h2 - h1) / (h1 * h2),
                    h1 / (h2 * (h1 + h2)),
                ),
                _ => (
                    h2 / (h1 * (h1 + h2)),
                    -(h1 + h2) / (h1 * h2),
                    (2.0 * h2 + h1) / (h2 * (h1 + h2)),
                ),
            };
            y[j - 1].coords * a + y[j].coords * b + y[j + 1].coords * c
        };
        // The second derivative of that parabola (the same wherever it is evaluated).
        let second = |j: usize| -> Vector3<f64> {
            let h1 = t[j] - t[j - 1];
            let h2 = t[j + 1] - t[j];
            (y[j - 1].coords / (h1 * (h1 + h2)) - y[j].coords / (h1 * h2)
                + y[j + 1].coords / (h2 * (h1 + h2)))
                * 2.0
        };
        velocities[0] = first(1, -1);
        accelerations[0] = second(1);
        for j in 1..n - 1 {
            velocities[j] = first(j, 0);
            accelerations[j] = second(j);
        }
        velocities[n - 1] = first(n - 2, 1);
        accelerations[n - 1] = second(n - 2);
        Derivatives {
            velocities,
            accelerations,
        }
    }
}
