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
    /// Training epochs of each of the three models (see [`DemoConfig::epochs_for`]).
    pub epochs: usize,
    /// Camera frames one training may visit (0 = `epochs` whatever the data): the full
    /// profile trains at the step budget of 20 epochs over the first default world's 600
    /// frames, so a world of many runs gets fewer epochs over more frames, not more steps.
    pub frame_budget: usize,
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
            frame_budget: 20 * 600,
            max_steps: 0,
            replay_frames: 60,
            routes: 20,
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
            frame_budget: 0,
            max_steps: 0,
            replay_frames: 8,
            routes: 4,
            sample_frames: 2,
            threads: 0,
        }
    }

    /// Epochs of a training over `training_frames` frames: `epochs`, or fewer (at least
    /// one) where the frame budget says so.
    pub fn epochs_for(&self, training_frames: usize) -> usize {
        if self.frame_budget == 0 || training_frames == 0 {
            return self.epochs;
        }
        ((self.frame_budget as f64 / training_frames as f64).round() as usize).clamp(1, self.epochs)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_full_profile_keeps_its_frame_budget_whatever_the_runs() {
        let full = DemoConfig::full();
        assert_eq!(
            full.epochs_for(600),
            20,
            "the first default world: 20 epochs"
        );
        assert_eq!(full.epochs_for(1800), 7, "six runs of 300 frames");
        assert_eq!(
            full.epochs_for(100),
            20,
            "never more than the profile's epochs"
        );
        assert_eq!(full.epochs_for(1_000_000), 1, "at least one epoch");
        let quick = DemoConfig::quick();
        assert_eq!(quick.epochs_for(1800), quick.epochs);
    }
}
