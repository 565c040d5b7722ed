//! Dynamic movement primitives (eq. 1): fitting, reproduction, generalisation, the two obstacle
//! couplings, the integration, and typed errors on bad input.
//!
//! Reference values are derived here, independently of the module: the demonstration is an
//! analytic minimum-jerk path, the one-basis fit is redone by hand, the coupling gradient by
//! central differences, and the uncoupled DMP without forcing against the closed-form solution of
//! a critically damped spring.

use linkavoid::dmp::{
    dynamic_potential, Coupling, Demonstration, Dmp, DmpParams, DmpState, Movement, Rollout,
    SphereObstacle, MIN_DISTANCE,
};
use linkavoid::Error;
use nalgebra::{Point3, Vector3};

const DT: f64 = 0.001;
const DEMO_DURATION: f64 = 2.0;

fn demo_start() -> Point3<f64> {
    Point3::new(0.4, -0.25, 0.3)
}

fn demo_goal() -> Point3<f64> {
    Point3::new(0.4, 0.25, 0.5)
}

/// The bump of the demonstrated path, along x: the demonstration's start and goal share x, so
/// that axis exercises the unscaled fallback (`s = 1`).
fn bump() -> Vector3<f64> {
    Vector3::new(0.1, 0.0, 0.0)
}

/// Minimum-jerk progress `s(u)`, `u = t / T`: zero velocity and acceleration at both ends.
fn min_jerk(u: f64) -> f64 {
    10.0 * u.powi(3) - 15.0 * u.powi(4) + 6.0 * u.powi(5)
}

/// The demonstrated path at time t: start to goal with a sideways bump, at rest at both ends.
fn demo_path(t: f64) -> Point3<f64> {
    let s = min_jerk(t / DEMO_DURATION);
    demo_start() + (demo_goal() - demo_start()) * s + bump() * (std::f64::consts::PI * s).sin()
}

/// The demonstration sampled at `rate` Hz.
fn demonstration(rate: f64) -> Demonstration {
    let n = (DEMO_DURATION * rate).round() as usize;
    let times: Vec<f64> = (0..=n).map(|i| i as f64 / rate).collect();
    let positions = times.iter().map(|&t| demo_path(t)).collect();
    Demonstration::new(times, positions)
}

fn steps(duration: f64) -> usize {
    (duration / DT).round() as usize
}

/// The sphere on the demonstrated path, where the bump peaks.
fn sphere_on_path() -> SphereObstacle {
    SphereObstacle::new(demo_path(0.5 * DEMO_DURATION), 0.05)
}

fn fitted() -> Dmp {
    Dmp::fit(&demonstration(100.0), &DmpParams::with_basis(50)).unwrap()
}

fn rms(errors: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = errors.fold((0.0, 0usize), |(s, n), e| (s + e * e, n + 1));
    (sum / n as f64).sqrt()
}

// ---------------------------------------------------------------------------------------------
// Reproduction and generalisation without obstacles

#[test]
fn rollout_reproduces_its_demonstration_within_a_millimetre() {
    let dmp = fitted();
    let movement = *dmp.demonstration();
    assert_eq!(movement.start, demo_start());
    assert_eq!(movement.goal, demo_goal());
    assert!((movement.tau - DEMO_DURATION).abs() < 1e-12);
    let path = dmp
        .rollout(&movement, &Coupling::None, &[], DT, steps(DEMO_DURATION))
        .unwrap();
    // Compare at every millisecond against the analytic demonstration.
    let error = rms(path
        .times
        .iter()
        .zip(&path.positions)
        .map(|(&t, y)| (y - demo_path(t)).norm()));
    assert!(error < 1e-3, "RMS reproduction error {error} m");
    let end = path.positions.last().unwrap();
    assert!((end - demo_goal()).norm() < 1e-3, "ends {end} m");
    assert!(path.velocities.last().unwrap().norm() < 5e-3);
}

#[test]
fn rollout_settles_at_the_goal_at_rest_after_twice_tau() {
    let dmp = fitted();
    let path = dmp
        .rollout(
            dmp.demonstration(),
            &Coupling::None,
            &[],
            DT,
            steps(2.0 * DEMO_DURATION),
        )
        .unwrap();
    assert!((path.positions.last().unwrap() - demo_goal()).norm() < 1e-4);
    assert!(path.velocities.last().unwrap().norm() < 1e-3);
}

/// Eq. 1 is linear in (y, z, g, f): a new start and goal with per-axis scaling `S` give the
/// reproduction mapped by `y -> y0' + S (y - y0)`, so the new path is the demonstration mapped the
/// same way, within `|S|` times the reproduction error.
#[test]
fn new_start_and_goal_keep_the_shape_and_arrive_at_rest() {
    let dmp = fitted();
    let start = Point3::new(0.5, -0.1, 0.2);
    let goal = Point3::new(0.5, 0.5, 0.35);
    let movement = Movement::new(start, goal, DEMO_DURATION);
    let scale = dmp.spatial_scale(&movement);
    // x: the demonstration's amplitude is zero, the fallback keeps it unscaled.
    let expected_scale = Vector3::new(1.0, 0.6 / 0.5, 0.15 / 0.2);
    assert!((scale - expected_scale).norm() < 1e-12, "scale {scale}");
    let path = dmp
        .rollout(
            &movement,
            &Coupling::None,
            &[],
            DT,
            steps(2.0 * DEMO_DURATION),
        )
        .unwrap();
    let transformed =
        |t: f64| start + (demo_path(t.min(DEMO_DURATION)) - demo_start()).component_mul(&scale);
    let error = rms(path
        .times
        .iter()
        .zip(&path.positions)
        .map(|(&t, y)| (y - transformed(t)).norm()));
    assert!(
        error < 1.2e-3,
        "RMS error against the transformed demonstration {error} m"
    );
    // The bump survives: half-way the path is 0.1 m out along x.
    let half = steps(0.5 * DEMO_DURATION);
    assert!((path.positions[half].x - (start.x + 0.1)).abs() < 2e-3);
    assert!((path.positions.last().unwrap() - goal).norm() < 1e-4);
    assert!(path.velocities.last().unwrap().norm() < 1e-3);
}

/// Temporal scaling: twice `tau` traces the same path in twice the time (samples at t and 2t).
#[test]
fn doubling_tau_slows_the_same_path_down() {
    let dmp = fitted();
    let fast = *dmp.demonstration();
    let slow = Movement {
        tau: 2.0 * fast.tau,
        ..fast
    };
    let obstacles = [sphere_on_path()];
    for coupling in [
        Coupling::None,
        Coupling::dynamic_potential(),
        Coupling::steering_angle(),
    ] {
        let a = dmp.rollout(&fast, &coupling, &obstacles, DT, 2000).unwrap();
        let b = dmp.rollout(&slow, &coupling, &obstacles, DT, 4000).unwrap();
        for n in (0..=2000).step_by(100) {
            // Semi-implicit Euler is first order in dt / tau: the two differ by O(dt).
            let gap = (a.positions[n] - b.positions[2 * n]).norm();
            assert!(gap < 2e-3, "{}: gap {gap} m at sample {n}", coupling.kind());
            let speed_ratio = b.velocities[2 * n] * 2.0 - a.velocities[n];
            assert!(speed_ratio.norm() < 1e-2);
        }
    }
}

#[test]
fn a_goal_equal_to_the_start_stays_put_without_dividing_by_zero() {
    let dmp = fitted();
    let here = Point3::new(0.3, 0.1, 0.6);
    let movement = Movement::new(here, here, 1.0);
    let scale = dmp.spatial_scale(&movement);
    // x keeps the demonstrated bump (its amplitude was zero already); y and z have nothing to scale.
    assert_eq!(scale, Vector3::new(1.0, 0.0, 0.0));
    let path = dmp
        .rollout(&movement, &Coupling::None, &[], DT, 1500)
        .unwrap();
    for y in &path.positions {
        assert!(y.coords.iter().all(|c| c.is_finite()));
        assert!((y.y - here.y).abs() < 1e-12 && (y.z - here.z).abs() < 1e-12);
    }
    assert!((path.positions.last().unwrap() - here).norm() < 1e-3);
}

/// A demonstration that returns to its start (a loop): no axis can be scaled, all replay it.
#[test]
fn a_demonstration_that_returns_to_its_start_is_replayed_unscaled() {
    let times: Vec<f64> = (0..=200).map(|i| f64::from(i) * 0.01).collect();
    let positions = times
        .iter()
        .map(|&t| {
            let s = min_jerk(t / 2.0);
            Point3::new(0.5, 0.0, 0.4)
                + Vector3::new(0.0, 0.1, 0.05) * (2.0 * std::f64::consts::PI * s).sin().abs()
        })
        .collect();
    let dmp = Dmp::fit(&Demonstration::new(times, positions), &DmpParams::default()).unwrap();
    let start = Point3::new(0.3, 0.3, 0.3);
    let movement = Movement::new(start, start, 2.0);
    assert_eq!(dmp.spatial_scale(&movement), Vector3::new(1.0, 1.0, 1.0));
    let path = dmp
        .rollout(&movement, &Coupling::None, &[], DT, 3000)
        .unwrap();
    let farthest = path
        .positions
        .iter()
        .map(|y| (y - start).norm())
        .fold(0.0, f64::max);
    assert!(
        (farthest - 0.05f64.hypot(0.1)).abs() < 5e-3,
        "excursion {farthest}"
    );
    assert!((path.positions.last().unwrap() - start).norm() < 1e-3);
}

// ---------------------------------------------------------------------------------------------
// Obstacle couplings

fn assert_clears_and_arrives(coupling: Coupling, obstacles: &[SphereObstacle]) -> Rollout {
    let dmp = fitted();
    let plain = dmp
        .rollout(
            dmp.demonstration(),
            &Coupling::None,
            obstacles,
            DT,
            steps(2.0 * DEMO_DURATION),
        )
        .unwrap();
    let (plain_min, _) = plain.min_distance(obstacles).unwrap();
    assert!(
        plain_min < 0.0,
        "the uncoupled path should cross an obstacle, min distance {plain_min}"
    );
    let path = dmp
        .rollout(
            dmp.demonstration(),
            &coupling,
            obstacles,
            DT,
            steps(2.0 * DEMO_DURATION),
        )
        .unwrap();
    let (min, at) = path.min_distance(obstacles).unwrap();
    assert!(
        min > 0.0,
        "{}: min distance {min} m at t = {} s",
        coupling.kind(),
        path.times[at]
    );
    let end = path.positions.last().unwrap();
    assert!(
        (end - demo_goal()).norm() < 2e-3,
        "{}: ends {} m from the goal",
        coupling.kind(),
        (end - demo_goal()).norm()
    );
    assert!(path.velocities.last().unwrap().norm() < 1e-2);
    path
}

#[test]
fn dynamic_potential_keeps_the_path_outside_a_sphere_on_it() {
    let path = assert_clears_and_arrives(Coupling::dynamic_potential(), &[sphere_on_path()]);
    println!(
        "dynamic potential: min distance {:?}",
        path.min_distance(&[sphere_on_path()])
    );
}

#[test]
fn steering_angle_keeps_the_path_outside_a_sphere_on_it() {
    let path = assert_clears_and_arrives(Coupling::steering_angle(), &[sphere_on_path()]);
    println!(
        "steering angle: min distance {:?}",
        path.min_distance(&[sphere_on_path()])
    );
}

#[test]
fn both_couplings_handle_several_spheres() {
    let obstacles = [
        SphereObstacle::new(demo_path(0.3 * DEMO_DURATION), 0.03),
        sphere_on_path(),
        SphereObstacle::new(demo_path(0.7 * DEMO_DURATION), 0.03),
    ];
    for coupling in [Coupling::dynamic_potential(), Coupling::steering_angle()] {
        let path = assert_clears_and_arrives(coupling, &obstacles);
        // Each sphere on its own is cleared too (min over all is positive).
        for o in &obstacles {
            assert!(path.min_distance(std::slice::from_ref(o)).unwrap().0 > 0.0);
        }
    }
}

#[test]
fn couplings_vanish_when_moving_away_or_standing_still() {
    let o = SphereObstacle::new(Point3::origin(), 0.1);
    let y = Point3::new(0.3, 0.0, 0.0);
    let away = Vector3::new(0.2, 0.05, 0.0);
    let still = Vector3::zeros();
    for coupling in [Coupling::dynamic_potential(), Coupling::steering_angle()] {
        assert_eq!(coupling.phi(&[o], &y, &still), Vector3::zeros());
    }
    assert_eq!(
        Coupling::dynamic_potential().phi(&[o], &y, &away),
        Vector3::zeros()
    );
    // The steering angle fades as exp(-beta phi): tiny, not zero, when heading away.
    let steer = Coupling::steering_angle().phi(&[o], &y, &away);
    assert!(steer.norm() < 1e-3 * 1000.0 * away.norm());
    assert_eq!(Coupling::None.phi(&[o], &y, &-away), Vector3::zeros());
}

/// `Phi = -grad_y U`: compared with central differences of the potential at seeded random
/// points and headings towards the sphere.
#[test]
fn dynamic_potential_phi_is_minus_the_gradient_of_its_potential() {
    let (lambda, beta) = (0.7, 2.5);
    let coupling = Coupling::DynamicPotential { lambda, beta };
    let o = SphereObstacle::new(Point3::new(0.1, -0.2, 0.3), 0.05);
    let mut seed = 0x2545_f491_4f6c_dd1d_u64;
    let mut uniform = move || {
        // xorshift64*: seeded, reproducible.
        seed ^= seed >> 12;
        seed ^= seed << 25;
        seed ^= seed >> 27;
        (seed.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut checked = 0;
    for _ in 0..200 {
        let dir = Vector3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5).normalize();
        let y = o.center + dir * (0.07 + 0.3 * uniform());
        let z = Vector3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5);
        if (y - o.center).dot(&z) > -0.05 * z.norm() * (y - o.center).norm() {
            continue; // Heading away or tangential: no field, nothing to check.
        }
        let h = 1e-6;
        let numeric = Vector3::from_fn(|a, _| {
            let mut e = Vector3::zeros();
            e[a] = h;
            -(dynamic_potential(lambda, beta, &o, &(y + e), &z)
                - dynamic_potential(lambda, beta, &o, &(y - e), &z))
                / (2.0 * h)
        });
        let phi = coupling.phi(&[o], &y, &z);
        assert!(
            (phi - numeric).norm() <= 1e-5 * (1.0 + numeric.norm()),
            "phi {phi} vs finite differences {numeric}"
        );
        checked += 1;
    }
    assert!(
        checked > 50,
        "only {checked} samples headed towards the sphere"
    );
}

#[test]
fn dynamic_potential_stays_finite_on_and_inside_the_surface() {
    let o = SphereObstacle::new(Point3::origin(), 0.1);
    let z = Vector3::new(-1.0, 0.2, 0.0);
    let on_clamp =
        Coupling::dynamic_potential().phi(&[o], &Point3::new(0.1 + MIN_DISTANCE, 0.0, 0.0), &z);
    assert!(on_clamp.x > 0.0 && on_clamp.iter().all(|c| c.is_finite()));
    for x in [0.1 + 0.5 * MIN_DISTANCE, 0.1, 0.1 - 1e-9, 0.05, 1e-12] {
        let phi = Coupling::dynamic_potential().phi(&[o], &Point3::new(x, 0.0, 0.0), &z);
        // Clamped: the field at MIN_DISTANCE on the same ray, pushing outwards (+x).
        assert!(
            (phi - on_clamp).norm() <= 1e-9 * on_clamp.norm(),
            "at x = {x}: {phi} vs {on_clamp}"
        );
    }
    // At the centre the direction is undefined: no push rather than NaN.
    assert_eq!(
        Coupling::dynamic_potential().phi(&[o], &Point3::origin(), &z),
        Vector3::zeros()
    );
}

/// `Phi = gamma R z phi exp(-beta phi)`: perpendicular to z, pointing away from the obstacle
/// in the plane of heading and obstacle, with the magnitude of the formula.
#[test]
fn steering_angle_turns_the_heading_away_from_the_obstacle() {
    let (gamma, beta) = (1000.0, 20.0 / std::f64::consts::PI);
    let coupling = Coupling::SteeringAngle { gamma, beta };
    let o = SphereObstacle::new(Point3::new(1.0, 0.0, 0.0), 0.1);
    let y = Point3::origin();
    let angle = 0.2f64;
    let z = Vector3::new(angle.cos(), angle.sin(), 0.0) * 0.5;
    let phi = coupling.phi(&[o], &y, &z);
    assert!(phi.dot(&z).abs() < 1e-9 * phi.norm());
    // Heading slightly to +y of the obstacle: turned further to +y, in the x-y plane.
    assert!(phi.y > 0.0 && phi.z.abs() < 1e-12);
    let expected = gamma * 0.5 * angle * (-beta * angle).exp();
    assert!((phi.norm() - expected).abs() < 1e-9 * expected);

    // Head-on: the plane is undefined, the path is still turned, by the same amount.
    let head_on = coupling.phi(&[o], &y, &Vector3::new(0.5, 0.0, 0.0));
    assert!(head_on.iter().all(|c| c.is_finite()));
    assert!(head_on.x.abs() < 1e-12);
    // phi = 0 there, so the magnitude is zero too; slightly off it is not.
    let near = coupling.phi(&[o], &y, &Vector3::new(0.5, 1e-7, 0.0));
    assert!(near.norm() > 0.0 && near.norm() < 1e-3);
}

// ---------------------------------------------------------------------------------------------
// The fit, the integration and the state

/// The path `y(t) = a t^2 + b t + y0` has exact three-point derivatives on any grid, so the fit
/// with one basis function can be redone by hand: `w = sum psi x f / sum psi x^2`.
#[test]
fn one_basis_fit_matches_a_hand_derived_regression() {
    let a = Vector3::new(0.3, -0.2, 0.05);
    let b = Vector3::new(0.1, 0.0, -0.4);
    let y0 = Point3::new(0.2, 0.1, 0.5);
    // Uneven times from 0.5 s to 1.7 s.
    let times: Vec<f64> = (0..40)
        .map(|i| 0.5 + 1.2 * (f64::from(i) / 39.0).powf(1.3))
        .collect();
    let path = |t: f64| y0 + a * (t * t) + b * t;
    let demo = Demonstration::new(times.clone(), times.iter().map(|&t| path(t)).collect());
    let derivatives = demo.derivatives();
    for (j, &t) in times.iter().enumerate() {
        assert!((derivatives.velocities[j] - (a * (2.0 * t) + b)).norm() < 1e-10);
        assert!((derivatives.accelerations[j] - a * 2.0).norm() < 1e-9);
    }

    let params = DmpParams {
        n_basis: 1,
        alpha_z: 20.0,
        beta_z: 5.0,
        alpha_x: 3.0,
        min_amplitude: 1e-4,
    };
    let dmp = Dmp::fit(&demo, &params).unwrap();
    // Documented basis: one centre at t = tau / 2, half height at both ends.
    let c = (-1.5f64).exp();
    let h = 4.0 * 2f64.ln() / (1.0 - (-3.0f64).exp()).powi(2);
    assert!((dmp.centers()[0] - c).abs() < 1e-15);
    assert!((dmp.widths()[0] - h).abs() < 1e-12);

    let tau = 1.2;
    let (k, d) = (100.0, 20.0);
    let goal = path(1.7);
    let mut numerator = Vector3::zeros();
    let mut denominator = 0.0;
    for &t in &times {
        let x = (-3.0 * (t - 0.5) / tau).exp();
        let psi = (-h * (x - c) * (x - c)).exp();
        let f = a * 2.0 * tau * tau - (goal - path(t)) * k + (a * (2.0 * t) + b) * d * tau;
        numerator += f * psi * x;
        denominator += psi * x * x;
    }
    let expected = numerator / denominator;
    for axis in 0..3 {
        let w = dmp.weights()[axis][0];
        assert!(
            (w - expected[axis]).abs() < 1e-9 * (1.0 + expected[axis].abs()),
            "axis {axis}: {w} vs {}",
            expected[axis]
        );
    }
    // With one basis the forcing term is w x s exactly.
    let x = 0.37;
    let f = dmp.forcing(x, &Vector3::new(1.0, 2.0, 0.5));
    assert!((f - expected.component_mul(&Vector3::new(1.0, 2.0, 0.5)) * x).norm() < 1e-9);
}

/// Two demonstrations with the same timing, start and goal give exactly the fit of their mean.
#[test]
fn fitting_several_demonstrations_averages_them() {
    let base = demonstration(100.0);
    let wobble = |sign: f64| {
        let positions = base
            .times
            .iter()
            .zip(&base.positions)
            .map(|(&t, p)| {
                let s = min_jerk(t / DEMO_DURATION);
                p + Vector3::new(0.0, 0.0, 0.02 * sign) * (2.0 * std::f64::consts::PI * s).sin()
            })
            .collect();
        Demonstration::new(base.times.clone(), positions)
    };
    let params = DmpParams::default();
    let both = Dmp::fit_many(&[wobble(1.0), wobble(-0.5)], &params).unwrap();
    let mean = Dmp::fit(&wobble(0.25), &params).unwrap();
    for axis in 0..3 {
        for (w1, w2) in both.weights()[axis].iter().zip(&mean.weights()[axis]) {
            assert!((w1 - w2).abs() < 1e-9 * (1.0 + w2.abs()));
        }
    }
    assert!((both.demonstration().goal - mean.demonstration().goal).norm() < 1e-15);
    // And differs from either one alone.
    let one = Dmp::fit(&wobble(1.0), &params).unwrap();
    assert!((one.weights()[2][25] - both.weights()[2][25]).abs() > 1.0);
}

/// Demonstrations of one motion at different places and speeds average in normalised form: two
/// scaled copies of the demonstration fit the same shape as the demonstration itself.
#[test]
fn averaging_normalises_start_goal_and_duration() {
    let base = demonstration(100.0);
    let copy = |stretch: f64, shift: Vector3<f64>, time_stretch: f64| {
        let times = base.times.iter().map(|t| 3.0 + t * time_stretch).collect();
        let positions = base
            .positions
            .iter()
            .map(|p| {
                demo_start()
                    + shift
                    + (p - demo_start()).component_mul(&Vector3::new(1.0, stretch, stretch))
            })
            .collect();
        Demonstration::new(times, positions)
    };
    let params = DmpParams::default();
    let both = Dmp::fit_many(
        &[
            copy(1.2, Vector3::new(0.1, 0.0, 0.0), 0.8),
            copy(0.8, Vector3::new(-0.1, 0.05, 0.0), 1.2),
        ],
        &params,
    )
    .unwrap();
    let movement = Movement::new(demo_start(), demo_goal(), DEMO_DURATION);
    let path = both
        .rollout(&movement, &Coupling::None, &[], DT, steps(DEMO_DURATION))
        .unwrap();
    let error = rms(path
        .times
        .iter()
        .zip(&path.positions)
        .map(|(&t, y)| (y - demo_path(t)).norm()));
    assert!(error < 1e-3, "RMS {error}");
}

#[test]
fn rollout_velocities_and_accelerations_are_the_differences_of_its_samples() {
    let dmp = fitted();
    let path = dmp
        .rollout(
            dmp.demonstration(),
            &Coupling::dynamic_potential(),
            &[sphere_on_path()],
            DT,
            1000,
        )
        .unwrap();
    assert_eq!(path.len(), 1001);
    for n in 0..1000 {
        let v = (path.positions[n + 1] - path.positions[n]) / DT;
        assert!((v - path.velocities[n + 1]).norm() < 1e-9);
        let a = (path.velocities[n + 1] - path.velocities[n]) / DT;
        assert!((a - path.accelerations[n]).norm() < 1e-6 * (1.0 + a.norm()));
        assert!((path.times[n] - n as f64 * DT).abs() < 1e-15);
        // The canonical system in closed form.
        assert!(
            (path.phase[n] - (-dmp.params().alpha_x * path.times[n] / DEMO_DURATION).exp()).abs()
                < 1e-12
        );
    }
}

/// With zero weights eq. 1 is a critically damped spring: `y(t) = g + (y0 - g)(1 + w t) e^{-w t}`,
/// `w = alpha_z / (2 tau)`. Semi-implicit Euler converges to it at first order in dt.
#[test]
fn zero_weights_follow_the_closed_form_critically_damped_spring() {
    let params = DmpParams::with_basis(10);
    let movement = Movement::new(Point3::new(0.1, 0.2, 0.3), Point3::new(-0.2, 0.5, 0.3), 1.5);
    let dmp = Dmp::from_weights(
        &params,
        [vec![0.0; 10], vec![0.0; 10], vec![0.0; 10]],
        movement,
    )
    .unwrap();
    let omega = params.alpha_z / (2.0 * movement.tau);
    let mut worst: f64 = 0.0;
    for dt in [0.002, 0.001] {
        let path = dmp
            .rollout(&movement, &Coupling::None, &[], dt, (3.0 / dt) as usize)
            .unwrap();
        let error = path
            .times
            .iter()
            .zip(&path.positions)
            .map(|(&t, y)| {
                let exact = movement.goal
                    + (movement.start - movement.goal) * ((1.0 + omega * t) * (-omega * t).exp());
                (y - exact).norm()
            })
            .fold(0.0, f64::max);
        // First order: about halves with dt.
        if worst > 0.0 {
            assert!(
                error < 0.6 * worst && error > 0.4 * worst,
                "{error} after {worst}"
            );
        }
        worst = error;
    }
    assert!(worst < 5e-3, "max error {worst} m at dt = 1 ms");
}

#[test]
fn stepping_state_by_state_matches_the_rollout() {
    let dmp = fitted();
    let movement = Movement::new(
        Point3::new(0.5, 0.0, 0.3),
        Point3::new(0.45, 0.3, 0.45),
        1.5,
    );
    let coupling = Coupling::steering_angle();
    let obstacles = [SphereObstacle::new(Point3::new(0.55, 0.15, 0.38), 0.04)];
    let path = dmp
        .rollout(&movement, &coupling, &obstacles, DT, 500)
        .unwrap();
    let mut state = DmpState::start(&movement);
    for n in 0..500 {
        assert!((state.y - path.positions[n]).norm() < 1e-12);
        assert!((state.velocity(movement.tau) - path.velocities[n]).norm() < 1e-12);
        assert!((state.x - path.phase[n]).abs() < 1e-15);
        state = dmp
            .step(&movement, &state, &coupling, &obstacles, DT)
            .unwrap();
    }
    assert!((state.t - 0.5).abs() < 1e-9);
}

#[test]
fn rebuilding_from_weights_gives_the_same_dmp() {
    let dmp = fitted();
    let rebuilt =
        Dmp::from_weights(dmp.params(), dmp.weights().clone(), *dmp.demonstration()).unwrap();
    assert_eq!(rebuilt, dmp);
}

// ---------------------------------------------------------------------------------------------
// Bad input

fn field(error: &Error) -> String {
    error.field().map(ToString::to_string).unwrap_or_default()
}

#[test]
fn bad_demonstrations_get_typed_errors_naming_the_field() {
    let params = DmpParams::default();
    let good = demonstration(10.0);

    let short = Demonstration::new(good.times[..4].to_vec(), good.positions[..4].to_vec());
    let e = Dmp::fit(&short, &params).unwrap_err();
    assert_eq!(field(&e), "demonstration.times");

    let mut mismatched = good.clone();
    mismatched.positions.pop();
    let e = Dmp::fit(&mismatched, &params).unwrap_err();
    assert!(matches!(
        e,
        Error::WrongLength {
            expected: 21,
            got: 20,
            ..
        }
    ));
    assert_eq!(field(&e), "demonstration.positions");

    let mut repeated = good.clone();
    repeated.times[3] = repeated.times[2];
    assert_eq!(
        field(&Dmp::fit(&repeated, &params).unwrap_err()),
        "demonstration.times[3]"
    );
    let mut backwards = good.clone();
    backwards.times[7] = 0.1;
    assert_eq!(
        field(&Dmp::fit(&backwards, &params).unwrap_err()),
        "demonstration.times[7]"
    );

    let mut nan_time = good.clone();
    nan_time.times[5] = f64::NAN;
    assert_eq!(
        field(&Dmp::fit(&nan_time, &params).unwrap_err()),
        "demonstration.times[5]"
    );
    let mut nan_position = good.clone();
    nan_position.positions[4].y = f64::NAN;
    assert_eq!(
        field(&Dmp::fit(&nan_position, &params).unwrap_err()),
        "demonstration.positions[4][1]"
    );
    let mut infinite = good.clone();
    infinite.positions[0].z = f64::INFINITY;
    assert_eq!(
        field(&Dmp::fit(&infinite, &params).unwrap_err()),
        "demonstration.positions[0][2]"
    );

    let e = Dmp::fit_many(&[good.clone(), nan_position], &params).unwrap_err();
    assert_eq!(field(&e), "demonstrations[1].positions[4][1]");
    assert_eq!(
        field(&Dmp::fit_many(&[], &params).unwrap_err()),
        "demonstrations"
    );
}

#[test]
fn bad_params_get_typed_errors() {
    let demo = demonstration(10.0);
    let cases = [
        (
            DmpParams {
                n_basis: 0,
                ..DmpParams::default()
            },
            "params.n_basis",
        ),
        (
            DmpParams {
                n_basis: 5000,
                ..DmpParams::default()
            },
            "params.n_basis",
        ),
        (
            DmpParams {
                alpha_z: 0.0,
                ..DmpParams::default()
            },
            "params.alpha_z",
        ),
        (
            DmpParams {
                beta_z: f64::NAN,
                ..DmpParams::default()
            },
            "params.beta_z",
        ),
        (
            DmpParams {
                alpha_x: -1.0,
                ..DmpParams::default()
            },
            "params.alpha_x",
        ),
        (
            DmpParams {
                min_amplitude: -1.0,
                ..DmpParams::default()
            },
            "params.min_amplitude",
        ),
    ];
    for (params, name) in cases {
        assert_eq!(field(&Dmp::fit(&demo, &params).unwrap_err()), name);
    }
    let e = Dmp::from_weights(
        &DmpParams::with_basis(3),
        [vec![0.0; 3], vec![0.0; 2], vec![0.0; 3]],
        Movement::new(demo_start(), demo_goal(), 1.0),
    )
    .unwrap_err();
    assert_eq!(field(&e), "weights.y");
    let e = Dmp::from_weights(
        &DmpParams::with_basis(2),
        [vec![0.0; 2], vec![0.0; 2], vec![0.0, f64::NAN]],
        Movement::new(demo_start(), demo_goal(), 1.0),
    )
    .unwrap_err();
    assert_eq!(field(&e), "weights.z[1]");
}

#[test]
fn bad_rollout_and_step_input_gets_typed_errors() {
    let dmp = fitted();
    let ok = *dmp.demonstration();
    let none = Coupling::None;
    let rollout_field =
        |movement: Movement, coupling: Coupling, obstacles: &[SphereObstacle], dt: f64| {
            field(
                &dmp.rollout(&movement, &coupling, obstacles, dt, 10)
                    .unwrap_err(),
            )
            .to_owned()
        };
    for tau in [0.0, -1.0, f64::NAN] {
        assert_eq!(rollout_field(Movement { tau, ..ok }, none, &[], DT), "tau");
    }
    for dt in [0.0, -0.001, f64::INFINITY, 0.5] {
        assert_eq!(rollout_field(ok, none, &[], dt), "dt");
    }
    let mut goal = ok.goal;
    goal.x = f64::NAN;
    assert_eq!(
        rollout_field(Movement { goal, ..ok }, none, &[], DT),
        "goal[0]"
    );
    let mut start = ok.start;
    start.z = f64::NEG_INFINITY;
    assert_eq!(
        rollout_field(Movement { start, ..ok }, none, &[], DT),
        "start[2]"
    );
    let bad_sphere = [sphere_on_path(), SphereObstacle::new(Point3::origin(), 0.0)];
    assert_eq!(
        rollout_field(ok, none, &bad_sphere, DT),
        "obstacles[1].radius"
    );
    let nan_sphere = [SphereObstacle::new(Point3::new(0.0, f64::NAN, 0.0), 0.1)];
    assert_eq!(
        rollout_field(ok, none, &nan_sphere, DT),
        "obstacles[0].center[1]"
    );
    assert_eq!(
        rollout_field(
            ok,
            Coupling::DynamicPotential {
                lambda: -1.0,
                beta: 2.0
            },
            &[],
            DT
        ),
        "coupling.dynamic_potential.lambda"
    );
    assert_eq!(
        rollout_field(
            ok,
            Coupling::DynamicPotential {
                lambda: 1.0,
                beta: 0.5
            },
            &[],
            DT
        ),
        "coupling.dynamic_potential.beta"
    );
    assert_eq!(
        rollout_field(
            ok,
            Coupling::SteeringAngle {
                gamma: f64::NAN,
                beta: 1.0
            },
            &[],
            DT
        ),
        "coupling.steering_angle.gamma"
    );
    let too_long = dmp.rollout(&ok, &none, &[], DT, 2_000_000).unwrap_err();
    assert_eq!(field(&too_long), "steps");

    let mut state = DmpState::start(&ok);
    state.z.y = f64::NAN;
    assert_eq!(
        field(&dmp.step(&ok, &state, &none, &[], DT).unwrap_err()),
        "state.z[1]"
    );
    let state = DmpState {
        x: 1.5,
        ..DmpState::start(&ok)
    };
    assert_eq!(
        field(&dmp.step(&ok, &state, &none, &[], DT).unwrap_err()),
        "state.x"
    );
    let state = DmpState::start(&ok);
    assert_eq!(
        field(&dmp.step(&ok, &state, &none, &[], -1.0).unwrap_err()),
        "dt"
    );
    assert_eq!(
        field(
            &dmp.step(&Movement { tau: 0.0, ..ok }, &state, &none, &[], DT)
                .unwrap_err()
        ),
        "tau"
    );
}

#[test]
fn obstacles_of_other_shapes_enter_by_an_enclosing_sphere() {
    use linkavoid::{Obstacle, ObstacleShape};
    use nalgebra::Isometry3;
    let sphere = SphereObstacle::from_obstacle(&Obstacle::sphere(Point3::new(0.1, 0.2, 0.3), 0.05));
    assert_eq!(
        sphere,
        SphereObstacle::new(Point3::new(0.1, 0.2, 0.3), 0.05)
    );
    let boxed = Obstacle {
        shape: ObstacleShape::Box {
            half_extents: Vector3::new(0.1, 0.2, 0.2),
        },
        pose: Isometry3::new(Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.3, 0.0, 0.0)),
        velocity: Vector3::zeros(),
    };
    let enclosing = SphereObstacle::from_obstacle(&boxed);
    assert_eq!(enclosing.center, Point3::new(1.0, 0.0, 0.0));
    assert!((enclosing.radius - 0.3).abs() < 1e-12);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]
    /// Any finite state, anywhere near or inside a sphere, steps to a finite state.
    #[test]
    fn a_step_from_any_finite_state_is_finite(
        y in proptest::array::uniform3(-0.3..0.3f64),
        z in proptest::array::uniform3(-2.0..2.0f64),
        x in 0.0..=1.0f64,
        which in 0..3usize,
    ) {
        let dmp = Dmp::fit(&demonstration(20.0), &DmpParams::with_basis(20)).unwrap();
        let movement = Movement::new(Point3::new(-0.2, 0.0, 0.1), Point3::new(0.2, 0.1, -0.1), 1.0);
        let coupling = [Coupling::None, Coupling::dynamic_potential(), Coupling::steering_angle()][which];
        let obstacles = [SphereObstacle::new(Point3::origin(), 0.1), SphereObstacle::new(Point3::new(0.1, 0.1, 0.0), 0.05)];
        let state = DmpState { t: 0.3, x, y: Point3::from(y), z: Vector3::from(z) };
        let next = dmp.step(&movement, &state, &coupling, &obstacles, DT).unwrap();
        proptest::prop_assert!(next.y.iter().chain(next.z.iter()).all(|c| c.is_finite()));
        proptest::prop_assert!((0.0..=1.0).contains(&next.x) && next.x <= x);
    }
}

/// Gains so large that the fit overflowed (`alpha_z = 1e308` used to be blamed on
/// `weights.x[0]`) are refused naming the gain, with its bound and the value written short.
#[test]
fn overflowing_gains_are_refused_naming_the_gain() {
    use linkavoid::dmp::{MAX_PHASE_GAIN, MAX_TRANSFORMATION_GAIN};
    let demo = demonstration(10.0);
    let d = DmpParams::default();
    for (params, name, bound) in [
        (
            DmpParams {
                alpha_z: 1e308,
                ..d
            },
            "params.alpha_z",
            MAX_TRANSFORMATION_GAIN,
        ),
        (
            DmpParams { beta_z: 1e300, ..d },
            "params.beta_z",
            MAX_TRANSFORMATION_GAIN,
        ),
        (
            DmpParams {
                alpha_x: 800.0,
                ..d
            },
            "params.alpha_x",
            MAX_PHASE_GAIN,
        ),
    ] {
        let err = Dmp::fit(&demo, &params).unwrap_err();
        assert_eq!(field(&err), name);
        let message = err.to_string();
        assert!(
            message.contains(&format!("must be at most {bound}")) && message.len() < 80,
            "{message}"
        );
    }
    // Every number in a message is short, also where no bound applies.
    let err = Dmp::fit(
        &demo,
        &DmpParams {
            min_amplitude: -1e308,
            ..d
        },
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .ends_with("must not be negative, got -1e308"),
        "{err}"
    );
    // At the bounds a DMP still fits and rolls out finitely.
    let params = DmpParams {
        alpha_z: MAX_TRANSFORMATION_GAIN,
        beta_z: MAX_TRANSFORMATION_GAIN / 4.0,
        alpha_x: MAX_PHASE_GAIN,
        ..d
    };
    let dmp = Dmp::fit(&demo, &params).unwrap();
    assert!(dmp.weights().iter().flatten().all(|w| w.is_finite()));
}

// ---------------------------------------------------------------------------------------------
// Stopping early

#[test]
fn work_told_to_stop_stops_at_its_next_check_and_work_told_to_go_on_is_the_plain_call() {
    use linkavoid::dmp::CHECK_EVERY;
    let demos = [demonstration(100.0)];
    let params = DmpParams::with_basis(50);
    let dmp = fitted();
    let movement = *dmp.demonstration();
    let steps = 1000;

    // Always yes: the same answer as the plain call, asked once per CHECK_EVERY samples/steps.
    let mut asked = 0;
    let fit = Dmp::fit_many_until(&demos, &params, || {
        asked += 1;
        true
    })
    .unwrap()
    .unwrap();
    assert_eq!(
        fit.weights(),
        Dmp::fit_many(&demos, &params).unwrap().weights()
    );
    assert_eq!(asked, demos[0].times.len().div_ceil(CHECK_EVERY));
    let mut asked = 0;
    let path = dmp
        .rollout_until(&movement, &Coupling::None, &[], DT, steps, || {
            asked += 1;
            true
        })
        .unwrap()
        .unwrap();
    let plain = dmp
        .rollout(&movement, &Coupling::None, &[], DT, steps)
        .unwrap();
    assert_eq!(path.positions, plain.positions);
    assert_eq!(asked, (steps + 1).div_ceil(CHECK_EVERY));

    // No after the third question: nothing more is computed, None comes back.
    let mut asked = 0;
    let stopped = Dmp::fit_many_until(&demos, &params, || {
        asked += 1;
        asked < 3
    })
    .unwrap();
    assert!(stopped.is_none());
    assert_eq!(asked, 3);
    let mut asked = 0;
    let stopped = dmp
        .rollout_until(&movement, &Coupling::None, &[], DT, steps, || {
            asked += 1;
            asked < 3
        })
        .unwrap();
    assert!(stopped.is_none());
    assert_eq!(asked, 3);

    // Bad input is still refused first.
    let e = dmp
        .rollout_until(&movement, &Coupling::None, &[], -1.0, steps, || false)
        .unwrap_err();
    assert_eq!(e.field().unwrap(), "dt");
}
