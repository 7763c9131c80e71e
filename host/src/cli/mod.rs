//! Argument parsing and dispatch. Each stage's arguments and driver live in their own
//! file here; the stage's logic lives in the library.

use clap::{Parser, Subcommand};

mod classes;
mod demo;
mod synth;
mod coproc;

/// Ground-surface labelling from traffic-participant trajectories (TrackletMapper).
///
/// Every stage reads the previous stage's outputs from disk and writes its own atomically,
/// so an interrupted run can simply be started again.
#[derive(Debug, Parser)]
#[command(name = "trackletmapper", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the surface classes: train ids, colours, loss weights.
    Classes,
    /// Synthesise recordings (camera, LiDAR, poses, detections, ground truth) of a world file.
    Synth(synth::SynthArgs),
    /// Run the pipeline on the built-in synthetic city and write a Markdown report.
    Demo(demo::DemoArgs),
    /// Stream observations to a map coprocessor (board or QEMU), request plans, check them.
    Coproc(coproc::CoprocArgs),
}

impl Cli {
    pub fn run(self) -> anyhow::Result<()> {
        match self.command {
            Command::Classes => classes::run(),
            Command::Synth(args) => synth::run(args),
            Command::Demo(args) => demo::run(args),
            Command::Coproc(args) => coproc::run(args),
        }
    }
}
