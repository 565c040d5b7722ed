//! Dynamic movement primitives (eq. 1 of the report) for the end-effector position.
//!
//! A DMP learns an end-effector path from a demonstration and generalises it to a new start,
//! goal and duration; an obstacle coupling term `Phi` bends the generated path away from
//! obstacles. Its velocity is the end-effector task `xdot_e` that the link-avoidance step
//! (eq. 26) then follows.
//!
//! # The model
//!
//! Each Cartesian axis is a transformation system, eq. 1,
//!
//! `tau zdot = K (g - y) - D z + f(x) + Phi`,  `tau ydot = z`,
//!
//! and the three share one canonical system `tau xdot = -alpha_x x` (the phase `x` runs from 1
//! towards 0). `K = alpha_z beta_z` and `D = alpha_z`; with `beta_z = alpha_z / 4` the system is
//! critically damped. The forcing term is
//!
//! `f(x) = s * x * sum_i psi_i(x) w_i / sum_i psi_i(x)`,  `psi_i(x) = exp(-h_i (x - c_i)^2)`,
//!
//! with Gaussian basis functions whose centres `c_i` are evenly spaced in time over `[0, tau]`,
//! and the per-axis spatial scaling of Ijspeert et al. (2013), `s = (g - y0) / (g_d - y0_d)`
//! (new movement over demonstrated movement). Where the demonstration's start and goal coincide
//! on an axis (`|g_d - y0_d| < min_amplitude`) the ratio is undefined and `s = 1`: that axis
//! replays the demonstrated excursion unscaled. A new goal equal to the new start gives `s = 0`
//! on the axes the demonstration moved along: the path stays at the start there, as asked, and
//! nothing is divided by zero.
//!
//! # Use
//!
//! [`Dmp::fit`] learns the weights `w_i` from a [`Demonstration`] by locally weighted regression
//! ([`Dmp::fit_many`] averages several demonstrations of one motion). The DMP is then plain,
//! immutable data: [`Dmp::rollout`] returns a whole path, [`Dmp::step`] advances one
//! [`DmpState`] by `dt` for a control loop. Both integrate with semi-implicit Euler.
//!
//! ```
//! use linkavoid::dmp::{Coupling, Demonstration, Dmp, DmpParams, Movement};
//! use nalgebra::Point3;
//!
//! // A straight, minimum-jerk demonstration of 0.3 m along y in 1 s.
//! let times: Vec<f64> = (0..=100).map(|i| f64::from(i) * 0.01).collect();
//! let positions = times
//!     .iter()
//!     .map(|&t| {
//!         let s = 10.0 * t.powi(3) - 15.0 * t.powi(4) + 6.0 * t.powi(5);
//!         Point3::new(0.5, 0.3 * s, 0.4)
//!     })
//!     .collect();
//! let dmp = Dmp::fit(&Demonstration::new(times, positions), &DmpParams::default())?;
//!
//! // The same shape towards another goal, in 2 s.
//! let movement = Movement::new(Point3::new(0.5, 0.0, 0.4), Point3::new(0.5, -0.2, 0.6), 2.0);
//! let path = dmp.rollout(&movement, &Coupling::None, &[], 0.001, 2000)?;
//! let end = path.positions.last().unwrap();
//! assert!((end - movement.goal).norm() < 1e-3);
//! # Ok::<(), linkavoid::Error>(())
//! ```

mod coupling;
mod demonstration;

pub use coupling::{dynamic_potential, Coupling, SphereObstacle, MIN_DISTANCE};
pub use demonstration::{Demonstration, Derivatives, MIN_DEMONSTRATION_SAMPLES};

use nalgebra::{Point3, Vector3};

use crate::error::{
    check_size, ensure_all_finite, ensure_finite, ensure_positive, Error, FieldPath, Result,
    SizeRule,
};

/// How many samples (of a fit) or steps (of a rollout) pass between two calls of the
/// `keep_going` of [`Dmp::fit_many_until`] and [`Dmp::rollout_until`]: with the most basis
/// functions that is about a millisecond of work, and the call costs nothing beside it.
pub const CHECK_EVERY: usize = 64;

/// The most basis functions a DMP may have (per axis): enough for any demonstration, few enough
/// that a request cannot make a step arbitrarily slow.
pub const MAX_BASIS_FUNCTIONS: usize = 1000;

/// The most steps one rollout may take (a million, 1000 s at 1 kHz, about 90 MB of path), so a
/// request cannot exhaust memory.
pub const MAX_ROLLOUT_STEPS: usize = 1_000_000;

/// The largest `alpha_z` and `beta_z` (1e4): a time constant of `tau / 5000` and a stiffness
/// `K` of 1e8 are far beyond any useful DMP, and larger gains overflow the forcing term's fit.
pub const MAX_TRANSFORMATION_GAIN: f64 = 1e4;

/// The largest `alpha_x` (100: the phase falls to `e^-100` at `t = tau`); beyond it the basis
/// centres underflow and their widths overflow.
pub const MAX_PHASE_GAIN: f64 = 100.0;

/// The parameters of a DMP, fixed when it is fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DmpParams {
    /// Number of Gaussian basis functions per axis. Default 50. More follow a demonstration more
    /// closely (a smooth 2 s demonstration is reproduced within a fraction of a millimetre with
    /// 50) and cost more per step (one `exp` each).
    pub n_basis: usize,
    /// `alpha_z` of eq. 1 (`D = alpha_z`), 1/unit phase time. Default 25: a time constant of
    /// `tau / 12.5`, quick enough to follow the forcing term, slow enough for `dt = tau / 1000`.
    pub alpha_z: f64,
    /// `beta_z` of eq. 1 (`K = alpha_z beta_z`). Default `alpha_z / 4 = 6.25`: critically
    /// damped, so the path reaches the goal without overshoot once the forcing term fades.
    pub beta_z: f64,
    /// `alpha_x` of the canonical system `tau xdot = -alpha_x x`. Default 4.6: the phase falls to
    /// 1 % at `t = tau`, so the forcing term has faded when the demonstrated duration is over.
    pub alpha_x: f64,
    /// Demonstrated start-to-goal distance along an axis, m, below which that axis is not
    /// scaled (`s = 1`). Default 1e-4 m: smaller amplitudes would multiply the shape by huge
    /// factors.
    pub min_amplitude: f64,
}

impl Default for DmpParams {
    fn default() -> Self {
        let alpha_z = 25.0;
        Self {
            n_basis: 50,
            alpha_z,
            beta_z: alpha_z / 4.0,
            alpha_x: 4.6,
            min_amplitude: 1e-4,
        }
    }
}

impl DmpParams {
    /// The defaults with `n_basis` basis functions.
    pub fn with_basis(n_basis: usize) -> Self {
        Self {
            n_basis,
            ..Self::default()
        }
    }

    /// Checks every parameter, naming `params.{name}`.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for `n_basis` outside `1..=MAX_BASIS_FUNCTIONS`, a gain that is
    /// not finite and positive or above its bound ([`MAX_TRANSFORMATION_GAIN`] for `alpha_z`
    /// and `beta_z`, [`MAX_PHASE_GAIN`] for `alpha_x`), or a negative `min_amplitude`.
    pub fn validate(&self) -> Result<()> {
        if self.n_basis == 0 || self.n_basis > MAX_BASIS_FUNCTIONS {
            return Err(Error::invalid(
                ("params", "n_basis"),
                format!(
                    "must be between 1 and {MAX_BASIS_FUNCTIONS}, got {}",
                    self.n_basis
                ),
            ));
        }
        for (name, value, max) in [
            (("params", "alpha_z"), self.alpha_z, MAX_TRANSFORMATION_GAIN),
            (("params", "beta_z"), self.beta_z, MAX_TRANSFORMATION_GAIN),
            (("params", "alpha_x"), self.alpha_x, MAX_PHASE_GAIN),
        ] {
            check_size(name, value, SizeRule::Positive, max)?;
        }
        crate::error::ensure_non_negative(("params", "min_amplitude"), self.min_amplitude)
    }

    /// `K = alpha_z beta_z` of eq. 1, the spring's stiffness.
    pub fn stiffness_gain(&self) -> f64 {
        self.alpha_z * self.beta_z
    }

    /// `D = alpha_z` of eq. 1, the spring's damping (not the step's `Params::max_damping`).
    pub fn damping_gain(&self) -> f64 {
        self.alpha_z
    }

    /// The basis centres `c_i = exp(-alpha_x t_i / tau)` at times `t_i = i tau / (n - 1)`
    /// evenly spaced over `[0, tau]` (one basis: at `tau / 2`), and widths `h_i = 4 ln 2 /
    /// (c_{i+1} - c_i)^2` so that neighbours cross at half height (the last takes its
    /// neighbour's width; one basis: it is at half height at both ends).
    pub fn basis(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.n_basis;
        let half_height = 4.0 * std::f64::consts::LN_2;
        if n == 1 {
            let c = (-0.5 * self.alpha_x).exp();
            let spacing = 1.0 - (-self.alpha_x).exp();
            return (vec![c], vec![half_height / (spacing * spacing)]);
        }
        let centers: Vec<f64> = (0..n)
            .map(|i| (-self.alpha_x * i as f64 / (n - 1) as f64).exp())
            .collect();
        let mut widths: Vec<f64> = centers
            .windows(2)
            .map(|pair| half_height / ((pair[1] - pair[0]) * (pair[1] - pair[0])))
            .collect();
        widths.push(widths[n - 2]);
        (centers, widths)
    }
}

/// What one movement asks of a DMP: where from, where to, how long.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Movement {
    /// Start position `y0`, m.
    pub start: Point3<f64>,
    /// Goal position `g` of eq. 1, m.
    pub goal: Point3<f64>,
    /// Temporal scaling `tau` of eq. 1, s: the duration of the movement (the demonstration's
    /// own duration reproduces its timing).
    pub tau: f64,
}

impl Movement {
    /// A movement from `start` to `goal` with temporal scaling `tau` s.
    pub fn new(start: Point3<f64>, goal: Point3<f64>, tau: f64) -> Self {
        Self { start, goal, tau }
    }

    /// Checks the movement, naming `start`, `goal` and `tau`.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for a position that is not finite or a `tau` that is not finite
    /// and positive.
    pub fn validate(&self) -> Result<()> {
        ensure_all_finite("start", self.start.coords.as_slice())?;
        ensure_all_finite("goal", self.goal.coords.as_slice())?;
        ensure_positive("tau", self.tau)
    }
}

/// The state of a DMP: eq. 1's `y` and `z` for each axis, the phase `x` and the time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DmpState {
    /// Time since the start of the movement, s.
    pub t: f64,
    /// Phase `x` of the canonical system, from 1 at the start towards 0.
    pub x: f64,
    /// Position `y`, m.
    pub y: Point3<f64>,
    /// Scaled velocity `z = tau * ydot`, m (per unit of `t / tau`).
    pub z: Vector3<f64>,
}

impl DmpState {
    /// At rest at the start of `movement`, phase 1, time 0.
    pub fn start(movement: &Movement) -> Self {
        Self {
            t: 0.0,
            x: 1.0,
            y: movement.start,
            z: Vector3::zeros(),
        }
    }

    /// The velocity `ydot = z / tau`, m/s: the end-effector task of the avoidance step.
    pub fn velocity(&self, tau: f64) -> Vector3<f64> {
        self.z / tau
    }

    /// Checks the state, naming `state.t`, `state.x`, `state.y`, `state.z`.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for a value that is not finite, or a phase outside `[0, 1]`.
    pub fn validate(&self) -> Result<()> {
        ensure_finite(("state", "t"), self.t)?;
        ensure_finite(("state", "x"), self.x)?;
        if !(0.0..=1.0).contains(&self.x) {
            return Err(Error::invalid(
                ("state", "x"),
                format!("the phase must lie in [0, 1], got {}", self.x),
            ));
        }
        ensure_all_finite(("state", "y"), self.y.coords.as_slice())?;
        ensure_all_finite(("state", "z"), self.z.as_slice())
    }
}

/// A whole generated path, sampled every `dt` from `t = 0`: `steps + 1` samples.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Rollout {
    /// Sample times, s.
    pub times: Vec<f64>,
    /// Positions `y`, m.
    pub positions: Vec<Point3<f64>>,
    /// Velocities `ydot = z / tau`, m/s.
    pub velocities: Vec<Vector3<f64>>,
    /// Accelerations `yddot = zdot / tau` from eq. 1 at each sample, m/s².
    pub accelerations: Vec<Vector3<f64>>,
    /// Phase `x` of the canonical system.
    pub phase: Vec<f64>,
}

impl Rollout {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// The smallest signed distance (m) from the path to the surface of any of `obstacles`, and
    /// the sample where it occurs; `None` without obstacles or samples.
    pub fn min_distance(&self, obstacles: &[SphereObstacle]) -> Option<(f64, usize)> {
        self.positions
            .iter()
            .enumerate()
            .flat_map(|(i, y)| obstacles.iter().map(move |o| (o.distance(y), i)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }
}

/// A discrete DMP for the Cartesian position: three transformation systems (eq. 1) sharing one
/// canonical system, with the weights learnt from a demonstration.
///
/// Plain data, immutable once built: share it between threads and calls; each rollout or
/// control loop owns its [`DmpState`].
#[derive(Debug, Clone, PartialEq)]
pub struct Dmp {
    params: DmpParams,
    centers: Vec<f64>,
    widths: Vec<f64>,
    weights: [Vec<f64>; 3],
    demonstration: Movement,
}

/// Per axis: demonstrated amplitude `g_d - y0_d` (or `None` when below `min_amplitude`).
fn amplitudes(start: &Point3<f64>, goal: &Point3<f64>, min_amplitude: f64) -> [Option<f64>; 3] {
    let a = goal - start;
    [0, 1, 2].map(|i| (a[i].abs() >= min_amplitude && a[i].abs() > 0.0).then_some(a[i]))
}

impl Dmp {
    /// Fits a DMP to one demonstration by locally weighted regression.
    ///
    /// The demonstration fixes `y0_d` (first position), `g_d` (last) and `tau_d` (duration);
    /// velocities and accelerations come from [`Demonstration::derivatives`]. At each sample the
    /// target forcing term is eq. 1 solved for `f` with `Phi = 0`,
    /// `f_target = tau_d^2 yddot - K (g_d - y) + D tau_d ydot`, at phase
    /// `x = exp(-alpha_x t / tau_d)`, and each weight solves its own weighted least-squares
    /// problem `w_i = sum psi_i(x) x f_target / sum psi_i(x) x^2` (Schaal and Atkeson's locally
    /// weighted regression; a basis that no sample reaches gets `w_i = 0`).
    ///
    /// # Errors
    /// As [`Dmp::fit_many`], with fields named `demonstration.*`.
    pub fn fit(demonstration: &Demonstration, params: &DmpParams) -> Result<Self> {
        Self::fit_named(
            std::slice::from_ref(demonstration),
            params,
            |_| FieldPath::new("demonstration"),
            || true,
        )
        .map(finished)
    }

    /// Fits one DMP to several demonstrations of the same motion, averaging them.
    ///
    /// The DMP's demonstrated movement is the mean start, mean goal and mean duration. Each
    /// demonstration's target forcing term is computed in its own time (`tau_k`, `y0_k`, `g_k`),
    /// brought to the mean movement's amplitudes by the spatial scaling `s`, and all samples
    /// enter one locally weighted regression. Demonstrations with the same timing, start and goal
    /// thus give exactly the fit of their mean path.
    ///
    /// # Errors
    /// - [`Error::InvalidInput`] (`demonstrations`) for an empty list;
    /// - [`Error::InvalidInput`] (`params.*`) from [`DmpParams::validate`];
    /// - the errors of [`Demonstration::validate`], named `demonstrations[k].*`.
    pub fn fit_many(demonstrations: &[Demonstration], params: &DmpParams) -> Result<Self> {
        Self::fit_many_until(demonstrations, params, || true).map(finished)
    }

    /// [`Dmp::fit_many`] that stops early when `keep_going` says so: it is called before the
    /// regression and every [`CHECK_EVERY`] samples, so that work nobody waits for any more (a
    /// caller whose deadline passed) ends within about a millisecond.
    ///
    /// # Returns
    /// `Ok(None)` when `keep_going` returned false, else the fit of [`Dmp::fit_many`].
    ///
    /// # Errors
    /// As [`Dmp::fit_many`].
    pub fn fit_many_until(
        demonstrations: &[Demonstration],
        params: &DmpParams,
        keep_going: impl FnMut() -> bool,
    ) -> Result<Option<Self>> {
        if demonstrations.is_empty() {
            return Err(Error::invalid(
                "demonstrations",
                "at least one demonstration is needed",
            ));
        }
        Self::fit_named(
            demonstrations,
            params,
            |k| FieldPath::new("demonstrations").index(k),
            keep_going,
        )
    }

    fn fit_named(
        demonstrations: &[Demonstration],
        params: &DmpParams,
        name: impl Fn(usize) -> FieldPath,
        mut keep_going: impl FnMut() -> bool,
    ) -> Result<Option<Self>> {
        params.validate()?;
        for (k, demo) in demonstrations.iter().enumerate() {
            demo.validate(&name(k))?;
        }
        let count = demonstrations.len() as f64;
        let mean = |point: fn(&Demonstration) -> Vector3<f64>| {
            demonstrations.iter().map(point).sum::<Vector3<f64>>() / count
        };
        let start = Point3::from(mean(|d| d.positions[0].coords));
        let goal = Point3::from(mean(|d| d.positions[d.positions.len() - 1].coords));
        let tau = demonstrations
            .iter()
            .map(Demonstration::duration)
            .sum::<f64>()
            / count;
        let reference = amplitudes(&start, &goal, params.min_amplitude);

        let (centers, widths) = params.basis();
        let (k_gain, d_gain) = (params.stiffness_gain(), params.damping_gain());
        // Per axis and basis: sum psi x f_target, and sum psi x^2.
        let mut numerators = [0, 1, 2].map(|_| vec![0.0; params.n_basis]);
        let mut denominators = vec![0.0; params.n_basis];
        let mut psi = vec![0.0; params.n_basis];
        let mut samples = 0usize;
        for demo in demonstrations {
            let n = demo.positions.len();
            let (y0, g) = (demo.positions[0], demo.positions[n - 1]);
            let tau_k = demo.duration();
            let own = amplitudes(&y0, &g, params.min_amplitude);
            // From this demonstration's amplitude to the reference one (1 where undefined).
            let to_reference = [0, 1, 2].map(|a| match (reference[a], own[a]) {
                (Some(r), Some(o)) => r / o,
                _ => 1.0,
            });
            let derivatives = demo.derivatives();
            for j in 0..n {
                if samples.is_multiple_of(CHECK_EVERY) && !keep_going() {
                    return Ok(None);
                }
                samples += 1;
                let x = (-params.alpha_x * (demo.times[j] - demo.times[0]) / tau_k).exp();
                for ((p, c), h) in psi.iter_mut().zip(&centers).zip(&widths) {
                    *p = (-h * (x - c) * (x - c)).exp();
                }
                let y = demo.positions[j];
                let f_target = derivatives.accelerations[j] * (tau_k * tau_k) - (g - y) * k_gain
                    + derivatives.velocities[j] * (d_gain * tau_k);
                for (i, p) in psi.iter().enumerate() {
                    denominators[i] += p * x * x;
                    for a in 0..3 {
                        numerators[a][i] += p * x * f_target[a] * to_reference[a];
                    }
                }
            }
        }
        let weights = numerators.map(|num| {
            num.iter()
                .zip(&denominators)
                .map(|(n, d)| if *d > 1e-300 { n / d } else { 0.0 })
                .collect()
        });
        let dmp = Self {
            params: *params,
            centers,
            widths,
            weights,
            demonstration: Movement::new(start, goal, tau),
        };
        dmp.check_weights()?;
        Ok(Some(dmp))
    }

    /// Rebuilds a DMP from its parts (as a client sends back what a fit returned): the
    /// parameters, the weights per axis (x, y, z; `params.n_basis` each) and the demonstrated
    /// movement. Centres and widths follow from the parameters ([`DmpParams::basis`]).
    ///
    /// # Errors
    /// [`Error::InvalidInput`] (`params.*`, `demonstration.*`, `weights.{x,y,z}[i]`) for a bad
    /// parameter, movement or non-finite weight; [`Error::WrongLength`] (`weights.{x,y,z}`) for
    /// a weight vector of the wrong length.
    pub fn from_weights(
        params: &DmpParams,
        weights: [Vec<f64>; 3],
        demonstration: Movement,
    ) -> Result<Self> {
        params.validate()?;
        ensure_all_finite(
            ("demonstration", "start"),
            demonstration.start.coords.as_slice(),
        )?;
        ensure_all_finite(
            ("demonstration", "goal"),
            demonstration.goal.coords.as_slice(),
        )?;
        ensure_positive(("demonstration", "tau"), demonstration.tau)?;
        for (axis, w) in ["x", "y", "z"].iter().zip(&weights) {
            if w.len() != params.n_basis {
                return Err(Error::WrongLength {
                    field: ("weights", *axis).into(),
                    expected: params.n_basis,
                    got: w.len(),
                });
            }
        }
        let (centers, widths) = params.basis();
        let dmp = Self {
            params: *params,
            centers,
            widths,
            weights,
            demonstration,
        };
        dmp.check_weights()?;
        Ok(dmp)
    }

    fn check_weights(&self) -> Result<()> {
        for (axis, w) in ["x", "y", "z"].iter().zip(&self.weights) {
            ensure_all_finite(("weights", *axis), w)?;
        }
        Ok(())
    }

    /// The parameters.
    pub fn params(&self) -> &DmpParams {
        &self.params
    }

    /// The weights `w_i` per axis (x, y, z), in the demonstration's units (m).
    pub fn weights(&self) -> &[Vec<f64>; 3] {
        &self.weights
    }

    /// The basis centres `c_i` (phase values).
    pub fn centers(&self) -> &[f64] {
        &self.centers
    }

    /// The basis widths `h_i`.
    pub fn widths(&self) -> &[f64] {
        &self.widths
    }

    /// The demonstrated movement: start `y0_d`, goal `g_d`, duration `tau_d`. Rolling it out
    /// reproduces the demonstration.
    pub fn demonstration(&self) -> &Movement {
        &self.demonstration
    }

    /// The per-axis spatial scaling `s = (g - y0) / (g_d - y0_d)` of the forcing term for
    /// `movement`, 1 on an axis where the demonstration's amplitude is below `min_amplitude`.
    pub fn spatial_scale(&self, movement: &Movement) -> Vector3<f64> {
        let demo = amplitudes(
            &self.demonstration.start,
            &self.demonstration.goal,
            self.params.min_amplitude,
        );
        let new = movement.goal - movement.start;
        Vector3::from_fn(|a, _| demo[a].map_or(1.0, |d| new[a] / d))
    }

    /// The forcing term `f(x)` of eq. 1 at phase `x` with spatial scaling `scale`
    /// ([`Dmp::spatial_scale`]).
    pub fn forcing(&self, x: f64, scale: &Vector3<f64>) -> Vector3<f64> {
        let mut sum_psi = 0.0;
        let mut sum = Vector3::zeros();
        for (i, (c, h)) in self.centers.iter().zip(&self.widths).enumerate() {
            let psi = (-h * (x - c) * (x - c)).exp();
            sum_psi += psi;
            sum += Vector3::new(self.weights[0][i], self.weights[1][i], self.weights[2][i]) * psi;
        }
        if sum_psi < 1e-300 {
            // Far outside every basis (not reached for x in [0, 1]): no forcing.
            return Vector3::zeros();
        }
        (sum * (x / sum_psi)).component_mul(scale)
    }

    /// `zdot` of eq. 1: `(K (g - y) - D z + f(x) + Phi) / tau`.
    fn zdot(
        &self,
        movement: &Movement,
        scale: &Vector3<f64>,
        state: &DmpState,
        coupling: &Coupling,
        obstacles: &[SphereObstacle],
    ) -> Vector3<f64> {
        let p = &self.params;
        ((movement.goal - state.y) * p.stiffness_gain() - state.z * p.damping_gain()
            + self.forcing(state.x, scale)
            + coupling.phi(obstacles, &state.y, &state.z))
            / movement.tau
    }

    /// One semi-implicit Euler step of `dt`, without checks; returns the new state and `zdot`
    /// at the old one.
    fn advance(
        &self,
        movement: &Movement,
        scale: &Vector3<f64>,
        state: &DmpState,
        coupling: &Coupling,
        obstacles: &[SphereObstacle],
        dt: f64,
    ) -> (DmpState, Vector3<f64>) {
        let zdot = self.zdot(movement, scale, state, coupling, obstacles);
        let z = state.z + zdot * dt;
        // The new velocity moves the position: stable for the stiff spring of eq. 1 where
        // explicit Euler would need a smaller dt.
        let y = state.y + z * (dt / movement.tau);
        // The canonical system in closed form: exact for any dt.
        let x = state.x * (-self.params.alpha_x * dt / movement.tau).exp();
        (
            DmpState {
                t: state.t + dt,
                x,
                y,
                z,
            },
            zdot,
        )
    }

    fn validate_call(
        &self,
        movement: &Movement,
        coupling: &Coupling,
        obstacles: &[SphereObstacle],
        dt: f64,
    ) -> Result<()> {
        movement.validate()?;
        coupling.validate()?;
        for (i, o) in obstacles.iter().enumerate() {
            o.validate(i)?;
        }
        ensure_positive("dt", dt)?;
        let max_dt = movement.tau / self.params.alpha_z;
        if dt > max_dt {
            return Err(Error::invalid(
                "dt",
                format!(
                    "must be at most tau / alpha_z = {max_dt} s for the integration to stay \
                     stable, got {dt}"
                ),
            ));
        }
        Ok(())
    }

    /// Advances `state` by `dt` s along eq. 1 towards `movement.goal`, with the coupling `Phi`
    /// of `obstacles`: one semi-implicit Euler step (`z` first, then `y` with the new `z`; the
    /// phase in closed form). A control loop (or the FMU) calls it once per period, starting
    /// from [`DmpState::start`], and sends [`DmpState::velocity`] to the avoidance step.
    ///
    /// # Behavior
    /// The movement may change between calls (a moving goal); the spatial scaling follows
    /// `movement.start` and `movement.goal` as given.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] naming `start`, `goal`, `tau`, `dt`, `state.*`, `coupling.*` or
    /// `obstacles[i].*`: a value that is not finite, a non-positive `tau`, `dt` or radius, a
    /// `dt` above `tau / alpha_z` (unstable), or a step whose result is not finite.
    pub fn step(
        &self,
        movement: &Movement,
        state: &DmpState,
        coupling: &Coupling,
        obstacles: &[SphereObstacle],
        dt: f64,
    ) -> Result<DmpState> {
        self.validate_call(movement, coupling, obstacles, dt)?;
        state.validate()?;
        let scale = self.spatial_scale(movement);
        let (next, _) = self.advance(movement, &scale, state, coupling, obstacles, dt);
        next.validate().map_err(|_| diverged())?;
        Ok(next)
    }

    /// Generates the path of `movement`: `steps` steps of `dt` from rest at the start
    /// ([`DmpState::start`]), with the coupling `Phi` of `obstacles`, sampled at every step.
    ///
    /// # Behavior
    /// The samples satisfy the integration exactly: `(y[n+1] - y[n]) / dt = ydot[n+1]` and
    /// `(ydot[n+1] - ydot[n]) / dt = yddot[n]`. A rollout of `tau / dt` steps ends when the
    /// demonstrated duration does; a few tenths of `tau` more let the last of the motion settle.
    ///
    /// # Errors
    /// As [`Dmp::step`], and [`Error::InvalidInput`] (`steps`) above [`MAX_ROLLOUT_STEPS`].
    pub fn rollout(
        &self,
        movement: &Movement,
        coupling: &Coupling,
        obstacles: &[SphereObstacle],
        dt: f64,
        steps: usize,
    ) -> Result<Rollout> {
        self.rollout_until(movement, coupling, obstacles, dt, steps, || true)
            .map(finished)
    }

    /// [`Dmp::rollout`] that stops early when `keep_going` says so: it is called every
    /// [`CHECK_EVERY`] steps (first before step 0), so that work nobody waits for any more (a
    /// caller whose deadline passed) ends within about a millisecond.
    ///
    /// # Returns
    /// `Ok(None)` when `keep_going` returned false, else the path of [`Dmp::rollout`].
    ///
    /// # Errors
    /// As [`Dmp::rollout`].
    pub fn rollout_until(
        &self,
        movement: &Movement,
        coupling: &Coupling,
        obstacles: &[SphereObstacle],
        dt: f64,
        steps: usize,
        mut keep_going: impl FnMut() -> bool,
    ) -> Result<Option<Rollout>> {
        self.validate_call(movement, coupling, obstacles, dt)?;
        if steps > MAX_ROLLOUT_STEPS {
            return Err(Error::invalid(
                "steps",
                format!("must be at most {MAX_ROLLOUT_STEPS}, got {steps}"),
            ));
        }
        let scale = self.spatial_scale(movement);
        let mut path = Rollout {
            times: Vec::with_capacity(steps + 1),
            positions: Vec::with_capacity(steps + 1),
            velocities: Vec::with_capacity(steps + 1),
            accelerations: Vec::with_capacity(steps + 1),
            phase: Vec::with_capacity(steps + 1),
        };
        let mut state = DmpState::start(movement);
        for n in 0..=steps {
            if n.is_multiple_of(CHECK_EVERY) && !keep_going() {
                return Ok(None);
            }
            let (next, zdot) = self.advance(movement, &scale, &state, coupling, obstacles, dt);
            // Times as n dt rather than a running sum, so they carry no accumulated rounding.
            path.times.push(n as f64 * dt);
            path.positions.push(state.y);
            path.velocities.push(state.velocity(movement.tau));
            path.accelerations.push(zdot / movement.tau);
            path.phase.push(state.x);
            state = next;
        }
        let finite = |v: &Vector3<f64>| v.iter().all(|c| c.is_finite());
        if !path.positions.iter().all(|p| finite(&p.coords))
            || !path.velocities.iter().all(finite)
            || !path.accelerations.iter().all(finite)
        {
            return Err(diverged());
        }
        Ok(Some(path))
    }
}

/// The result of work whose `keep_going` always said yes.
fn finished<T>(result: Option<T>) -> T {
    result.expect("work told to keep going finishes")
}

fn diverged() -> Error {
    Error::invalid(
        "dt",
        "the integration diverged; use a smaller dt or weaker coupling gains",
    )
}
