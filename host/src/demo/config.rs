//! What a demo run does: the default configuration (the default world, full training, a
//! longer replay) and `--quick` (the small world, a few epochs, a short replay) that CI runs
//! end to end. Every stage's completion key is derived from these values, so changing one
//! redoes the stages it affects (and those after them).

use serde::Serialize;

/// The small world, built in like the default one (`worlds/small.toml`).
pub const SMALL_WORLD: &str = include_str!("../../../worlds/small.toml");

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DemoConfig {
    /// `"default"` or `"quick"`.
    pub profile: String,
    /// World file; `None` = the built-in world of the profile.
    pub world: Option<std::path::PathBuf>,
    /// Training epochs of each of the three models.
    pub epochs: usize,
    /// Stop training after this many steps (0 = no limit).
    pub max_steps: usize,
    /// Camera frames of the eval run replayed through the coprocessor.
    pub replay_frames: usize,
    /// Routes planned across the city.
    pub routes: usize,
    /// Sample frames shown with predictions beside ground truth.
    pub sample_frames: usize,
    /// Worker threads (0 = all cores); not part of any stage key.
    pub threads: usize,
}

impl DemoConfig {
    /// The full demo on the default world (the training length is `train`'s default,
    /// which reaches its mIoU target on that world; docs/BENCHMARKS.md).
    pub fn full() -> DemoConfig {
        DemoConfig {
            profile: "default".into(),
            world: None,
            epochs: 20,
            max_steps: 0,
            replay_frames: 60,
            routes: 3,
            sample_frames: 3,
            threads: 0,
        }
    }

    /// The CI configuration: the small world (24 + 12 frames), short training.
    pub fn quick() -> DemoConfig {
        DemoConfig {
            profile: "quick".into(),
            world: None,
            epochs: 6,
            max_steps: 0,
            replay_frames: 8,
            routes: 2,
            sample_frames: 2,
            threads: 0,
        }
    }

    /// The built-in world text of the profile (when no `--world` is given).
    pub fn builtin_world(&self) -> (&'static str, &'static str) {
        if self.profile == "quick" {
            ("worlds/small.toml (built in)", SMALL_WORLD)
        } else {
            (
                "worlds/default.toml (built in)",
                crate::synth::world::DEFAULT_WORLD,
            )
        }
    }
}
