//! Helpers shared by the integration tests: fixture paths, a seeded generator, the copy of
//! PyBullet's data, and the reference files.
#![allow(dead_code)] // each test binary uses a different subset

use std::path::{Path, PathBuf};

use linkavoid::{RobotModel, UrdfOptions};

/// The workspace root (the folder holding `core/`).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("core/ has a parent")
        .to_path_buf()
}

/// `core/tests/fixtures/<name>`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Options that find the fixtures' `package://fixture_parts/...` meshes.
pub fn fixture_options(tip: Option<&str>) -> UrdfOptions {
    UrdfOptions {
        base_link: None,
        tip_link: tip.map(str::to_string),
        package_paths: vec![fixture("packages")],
        mesh_root: None,
    }
}

/// The fixture chain with every joint type and geometry, tip `tool`.
pub fn fixture_chain() -> RobotModel {
    RobotModel::from_urdf_file(fixture("chain.urdf"), &fixture_options(Some("tool")))
        .expect("the fixture chain loads")
}

/// The project's iiwa14.
pub fn iiwa14() -> RobotModel {
    RobotModel::from_urdf_file(
        workspace().join("urdf/iiwa14.urdf"),
        &UrdfOptions::default(),
    )
    .expect("urdf/iiwa14.urdf loads")
}

/// PyBullet's robot descriptions and meshes the tests read: `tests/reference/pybullet_data`,
/// copied from PyBullet's `pybullet_data` by `tools/make_reference.py` (its README names the
/// source and license), so the tests need no Python environment.
///
/// # Panics
/// Naming the folder and the script that makes it when it is absent.
pub fn pybullet_data() -> PathBuf {
    let folder = workspace().join("tests/reference/pybullet_data");
    assert!(
        folder.join("README.md").is_file(),
        "{} is missing; it is made by tools/make_reference.py and committed",
        folder.display()
    );
    folder
}

/// Resolves a reference file's `urdf` entry: `pybullet_data/...` inside [`pybullet_data`],
/// anything else relative to the workspace.
pub fn reference_urdf(path: &str) -> PathBuf {
    match path.strip_prefix("pybullet_data/") {
        Some(rest) => pybullet_data().join(rest),
        None => workspace().join(path),
    }
}

/// Reads `tests/reference/<name>` as JSON.
///
/// # Panics
/// Naming the file and the script that makes it when it is absent or malformed.
pub fn reference(name: &str) -> serde_json::Value {
    let path = workspace().join("tests/reference").join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e}; the reference data is made by tools/make_reference.py and committed",
            path.display()
        )
    });
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A small seeded generator (SplitMix64): reproducible without a dependency.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// A configuration within the joint limits (within ±π where a joint has none).
    pub fn configuration(&mut self, model: &RobotModel) -> Vec<f64> {
        model
            .joints
            .iter()
            .map(|j| {
                let lo = j.limits.lower.max(-std::f64::consts::PI);
                let hi = j.limits.upper.min(std::f64::consts::PI);
                self.uniform(lo, hi)
            })
            .collect()
    }
}
