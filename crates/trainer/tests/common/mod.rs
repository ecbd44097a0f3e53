//! Shared helpers of the trainer's integration tests: the shipped configs, the scenario
//! configs of the systems and shapes beyond the paper, typed plants, the alpha-net's poles
//! of an episode, and scratch directories.
#![allow(dead_code)]

pub mod plants;

use std::path::{Path, PathBuf};

use alphanet::AlphaNet;
use trainer::Config;
use trainer::problem::{Problem, net_poles};
use trainer::sampler::Episode;

/// A shipped config from `configs/`.
pub fn config(name: &str) -> Config {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    Config::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// A config from TOML text that must be valid.
pub fn toml(text: &str) -> Config {
    Config::from_toml_str(text).unwrap_or_else(|e| panic!("{e}\nin\n{text}"))
}

/// The 3D double integrator (`n = 6`) around an axis-aligned ellipsoid.
pub const DI3D_ELLIPSOID: &str = r#"
[system]
order = 2
dim = 3
[task]
goal = [1.0, 0.0, 0.0]
start_low = [-1.2, -0.2, -0.2]
start_high = [-0.8, 0.2, 0.2]
[[env.obstacles]]
shape = "ellipsoid"
center_mean = [0.0, 0.0, 0.0]
"#;

/// The 3D double integrator around a sphere.
pub const DI3D_SPHERE: &str = r#"
[system]
order = 2
dim = 3
[task]
goal = [1.0, 0.0, 0.0]
start_low = [-1.2, -0.2, -0.2]
start_high = [-0.8, 0.2, 0.2]
[[env.obstacles]]
shape = "sphere"
center_mean = [0.0, 0.0, 0.0]
"#;

/// The unicycle (`[px, py, theta, v]`, RK4 with 2 substeps) around an ellipse, the
/// heading not weighted in the loss.
pub const UNICYCLE: &str = r#"
[system]
kind = "unicycle"
substeps = 2
[task]
loss_weights = [1.0, 1.0, 0.0, 1.0]
"#;

/// The planar drag point mass around a circle.
pub const DRAG: &str = r#"
[system]
kind = "drag"
[[env.obstacles]]
shape = "circle"
"#;

/// The double integrator with moving starts: the start box covers the velocity entries
/// (whole-state box), so the validity bound `b_1 = -h'/h + eps` varies and binds.
pub const MOVING_DI: &str = r#"
[system]
order = 2
[task]
start_low = [-1.2, -0.2, 0.5, -0.5]
start_high = [-0.8, 0.2, 1.5, 0.5]
"#;

/// The alpha-net's poles (`m x r`) of `episode`.
pub fn poles(problem: &dyn Problem, net: &AlphaNet, episode: &Episode) -> Vec<f64> {
    let m = episode.envs.len();
    let mut ws: Vec<_> = (0..m).map(|_| net.workspace()).collect();
    let mut p = vec![0.0; m * problem.config().order()];
    net_poles(problem, net, episode, &mut ws, &mut p).expect("poles of the episode");
    p
}

/// The bit patterns of `v` (for bit-identity assertions).
pub fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// A fresh, empty directory under the system temp dir, unique to this process and `tag`;
/// removed again when the guard drops.
pub struct TempDir(PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("trainer-test-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    /// The names of the entries of the directory, sorted.
    pub fn entries(&self) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(&self.0)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
