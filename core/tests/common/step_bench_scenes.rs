//! The iiwa14 scenes of the step benchmark (`benches/step.rs`), shared with
//! `examples/step_instructions.rs`, which counts the same steps' instructions.

use linkavoid::Obstacle;
use nalgebra::Point3;

/// The iiwa14's posture in every scene.
pub const HOME: [f64; 7] = [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0];

/// Spheres placed around the arm at `HOME` by a seeded generator: the first one near the
/// forearm, so that even the single-obstacle case exercises the avoidance.
pub fn obstacles(count: usize) -> Vec<Obstacle> {
    let mut state: u64 = 0x5EED_0F57_E9E9;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = vec![Obstacle::sphere(Point3::new(0.45, 0.0, 0.5), 0.05)];
    while out.len() < count {
        let center = Point3::new(
            -0.2 + 1.0 * uniform(),
            -0.6 + 1.2 * uniform(),
            0.1 + 1.0 * uniform(),
        );
        out.push(Obstacle::sphere(center, 0.03 + 0.07 * uniform()));
    }
    out
}
