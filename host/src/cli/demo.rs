//! `trackletmapper demo [--out DIR] [--quick] [--world FILE] [--threads N] [--quiet]`: the whole
//! pipeline on the built-in synthetic city, in the paper's order, ending with
//! `report.md`, `report.html` and `report.json` in DIR.
//!
//! Most stages are the CLI subcommands themselves, run in process from the argument list a
//! user would type (parsed by the same [`super::Cli`]): the demo exercises exactly the
//! commands the README documents, and the report lists them. The plan, the onboard replay
//! and the pictures call the library directly (the routes are picked from the map; the
//! replay needs a board on a thread). Markers, timings and peak memory:
//! `trackletmapper::demo::stages`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::Parser;

use trackletmapper::demo::config::DemoConfig;
use trackletmapper::demo::pictures;
use trackletmapper::demo::report::{self, Layout, Picture, RunInfo, MODELS};
use trackletmapper::demo::stages::StageRunner;
use trackletmapper::demo::{html, replay, routes};
use trackletmapper::map::export::files;
use trackletmapper::plan::route::{plan_routes, MapSource, PlanSettings, RouteRequest};
use trackletmapper::recording::{BevMap, Recording};
use trackletmapper::segment::infer::Segmenter;
use trackletmapper::synth::World;

use super::common::CommonArgs;

#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Output directory (a rerun continues where the last one stopped).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// The CI configuration: the small world, short training, a short replay (≤ 5 min).
    #[arg(long)]
    pub quick: bool,
    /// World file; the profile's built-in world (default.toml, small.toml with --quick) if
    /// omitted.
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Seconds the build took (scripts/demo.sh passes it), shown in the report.
    #[arg(long)]
    pub build_seconds: Option<f64>,
    /// Passed on to every stage the demo runs.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// FNV-1a of a text: a stable stage key for the world (not for security).
fn digest(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// A CLI stage: its argument list (without the program name).
struct Command(Vec<String>);

impl Command {
    fn new(args: &[&str]) -> Command {
        Command(args.iter().map(|a| a.to_string()).collect())
    }
    fn arg(mut self, a: impl Into<String>) -> Command {
        self.0.push(a.into());
        self
    }
    /// The stage key and the command shown in the report (no `--threads` / `--quiet`:
    /// they do not change the outputs).
    fn text(&self) -> String {
        format!("trackletmapper {}", self.0.join(" "))
    }
    fn run(&self, common: &CommonArgs) -> anyhow::Result<()> {
        let mut argv = vec!["trackletmapper".to_string()];
        argv.extend(self.0.iter().cloned());
        argv.extend(common.to_args());
        let cli = super::Cli::try_parse_from(&argv)
            .map_err(|e| anyhow::anyhow!("demo: internal command {argv:?}: {e}"))?;
        cli.run()
    }
    /// Appends every path of `paths`.
    fn paths(mut self, paths: &[PathBuf]) -> Command {
        self.0.extend(paths.iter().map(|p| s(p)));
        self
    }
}

fn train_command(layout: &Layout, cfg: &DemoConfig, labels: &str, name: &str) -> Command {
    Command::new(&["train"])
        .paths(&layout.train_recordings())
        .arg("--val")
        .paths(&layout.eval_recordings())
        .arg("--labels")
        .arg(labels)
        .arg("--out")
        .arg(s(&layout.model(name)))
        .arg("--epochs")
        .arg(cfg.epochs.to_string())
        .arg("--max-steps")
        .arg(cfg.max_steps.to_string())
        .arg("--resume")
}

pub fn run(args: DemoArgs) -> anyhow::Result<()> {
    let mut cfg = if args.quick {
        DemoConfig::quick()
    } else {
        DemoConfig::full()
    };
    cfg.world = args.world.clone();
    cfg.threads = args.common.threads;
    if args.common.threads > 0 {
        // Threads of their own (training's batch preparation, the replay's board) use the
        // global pool; ignore "already built" (tests).
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(args.common.threads)
            .build_global();
    }
    let common = &args.common;
    let (world_path, world_text) = match &cfg.world {
        Some(p) => (
            p.display().to_string(),
            std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?,
        ),
        None => {
            let (p, t) = cfg.builtin_world();
            (p.to_string(), t.to_string())
        }
    };
    let world = World::parse(Path::new(&world_path), &world_text)?;
    let layout = Layout::new(&args.out, &world).with_context(|| world_path.clone())?;
    let training_frames: usize = world
        .runs
        .iter()
        .filter(|r| layout.train_runs.contains(&r.name))
        .map(|r| r.camera_frames as usize)
        .sum();
    cfg.epochs = cfg.epochs_for(training_frames);
    std::fs::create_dir_all(&layout.out)
        .with_context(|| format!("{}: cannot create", layout.out.display()))?;
    println!(
        "demo ({} profile): world {} ({} training, {} held-out runs) -> {}",
        cfg.profile,
        world_path,
        layout.train_runs.len(),
        layout.eval_runs.len(),
        layout.out.display()
    );

    let (train, eval) = (layout.train_recordings(), layout.eval_recordings());
    // Every run of the area at once: the area rule labels each from all of them together.
    let annotate = Command::new(&["annotate"])
        .paths(&train)
        .paths(&eval)
        .arg("--rule")
        .arg("area")
        .arg("--variant")
        .arg("d0,ego");
    // The sparse labels weigh their classes by median-frequency balancing: footprints label a
    // class by the traffic seen, not by its area (of D0's labelled pixels 1.6 % are Road and
    // 0.45 % Crossing), and the fixed weights leave the D0 model predicting little of either
    // (docs/BENCHMARKS.md, "Class weights"). D1 is dense and keeps the fixed weights.
    let trains: Vec<(String, Command)> = [("ego", "annotation/ego"), ("d0", "annotation/d0")]
        .iter()
        .map(|(m, l)| {
            let train = train_command(&layout, &cfg, l, m)
                .arg("--class-weights")
                .arg("balanced");
            (format!("train {m}"), train)
        })
        .collect();
    let map_cmd = |m: &str| {
        Command::new(&["map"])
            .paths(&train)
            .arg("--model")
            .arg(s(&layout.model(m)))
            .arg("--out")
            .arg(s(&layout.map(m)))
    };
    let reproject = Command::new(&["reproject"])
        .paths(&train)
        .arg("--map")
        .arg(s(&layout.map("d0")));
    let train_d1 = train_command(&layout, &cfg, "annotation/d1", "d1");
    // Held-out runs: the three models, the tracks, the ego and D0 labels.
    let eval_heldout: Vec<Command> = layout
        .eval_runs
        .iter()
        .map(|run| {
            let mut c = Command::new(&["eval"])
                .arg(s(&layout.run(run)))
                .arg("--model");
            for m in MODELS {
                c = c.arg(s(&layout.model(m)));
            }
            c.arg("--tracks")
                .arg("annotation/tracks.txt")
                .arg("--labels")
                .arg("annotation/ego")
                .arg("annotation/d0")
                .arg("--out")
                .arg(s(&layout.heldout_eval_dir(run)))
        })
        .collect();
    // Training runs: every label dataset; Table H of map d0 against the first one's gt/bev.png
    // (one city: every run's is the same).
    let eval_train: Vec<Command> = layout
        .train_runs
        .iter()
        .enumerate()
        .map(|(k, run)| {
            let c = Command::new(&["eval"])
                .arg(s(&layout.run(run)))
                .arg("--labels")
                .arg("annotation/ego")
                .arg("annotation/d0")
                .arg("annotation/d1");
            let c = if k == 0 {
                c.arg("--map").arg(s(&layout.map("d0")))
            } else {
                c
            };
            c.arg("--out").arg(s(&layout.train_eval_dir(run)))
        })
        .collect();
    let eval_map_d1 = Command::new(&["eval"])
        .arg(s(&layout.train_run()))
        .arg("--map")
        .arg(s(&layout.map("d1")))
        .arg("--out")
        .arg(s(&layout.eval_dir("map-d1")));
    let joined = |cs: &[Command]| cs.iter().map(Command::text).collect::<Vec<_>>().join("\n");
    let mut commands: Vec<(String, String)> = vec![
        (
            "synth".into(),
            format!(
                "trackletmapper synth --world WORLD.toml --out {}",
                s(&layout.data())
            ),
        ),
        ("annotate".into(), annotate.text()),
    ];
    for (name, c) in &trains {
        commands.push((name.clone(), c.text()));
    }
    commands.push(("map d0".into(), map_cmd("d0").text()));
    commands.push(("reproject d1".into(), reproject.text()));
    commands.push(("train d1".into(), train_d1.text()));
    commands.push(("eval (held-out runs)".into(), joined(&eval_heldout)));
    commands.push(("eval (training runs)".into(), joined(&eval_train)));
    commands.push(("map d1".into(), map_cmd("d1").text()));
    commands.push(("eval (map d1)".into(), eval_map_d1.text()));

    let mut runner = StageRunner::new(&layout.out, 12)?;

    // 1. synth
    runner.run("synth", &format!("synth {}", digest(&world_text)), || {
        let (summaries, secs) = super::synth::synthesize(&world, &layout.data(), common)?;
        let info: Vec<RunInfo> = summaries
            .iter()
            .map(|r| RunInfo {
                name: r.name.clone(),
                split: r.split.clone(),
                camera_frames: r.camera_frames,
                lidar_scans: r.lidar_scans,
                detections: r.detections,
                gt_boxes: r.gt_boxes,
                distance_m: r.distance_m,
            })
            .collect();
        trackletmapper::fsutil::write_bytes_atomic(
            &layout.synth_json(),
            &serde_json::to_vec_pretty(&info)?,
        )?;
        println!("synthesised {} runs in {secs:.1} s", info.len());
        anyhow::Ok(())
    })?;
    // 2. annotate
    runner.run("annotate", &annotate.text(), || annotate.run(common))?;
    // 3–4. train ego, d0 (training resumes from its checkpoint after an interruption)
    for (name, c) in &trains {
        train_stage(&mut runner, &layout, name, c, common)?;
    }
    // 5. map with the D0 model (writes mesh.ply)
    runner.run("map-d0", &map_cmd("d0").text(), || {
        map_cmd("d0").run(common)
    })?;
    // 6. reproject: D1
    runner.run("reproject-d1", &reproject.text(), || reproject.run(common))?;
    // 7. train d1
    train_stage(&mut runner, &layout, "train d1", &train_d1, common)?;
    // 8. eval: images (held-out), labels + tracks + BEV
    runner.run(
        "eval",
        &format!("{}\n{}", joined(&eval_heldout), joined(&eval_train)),
        || {
            for c in eval_heldout.iter().chain(&eval_train) {
                c.run(common)?;
            }
            anyhow::Ok(())
        },
    )?;
    // 9. map with the D1 model
    runner.run(
        "map-d1",
        &format!("{}\n{}", map_cmd("d1").text(), eval_map_d1.text()),
        || {
            map_cmd("d1").run(common)?;
            eval_map_d1.run(common)
        },
    )?;
    // 10. plan routes across the city, and grade them against the true map: how much of
    // their length runs on true road (outside crossings), on obstacles, on unseen cells
    let eval_routes = Command::new(&["eval"])
        .arg(s(&layout.train_run()))
        .arg("--routes")
        .arg(s(&layout.plan_dir().join("routes.json")))
        .arg("--out")
        .arg(s(&layout.eval_dir("routes")));
    runner.run(
        "plan",
        &format!(
            "plan {} random far-apart routes on maps/d1\n{}",
            cfg.routes,
            eval_routes.text()
        ),
        || {
            plan_stage(&layout, cfg.routes)?;
            eval_routes.run(common)
        },
    )?;
    // 11. onboard replay
    runner.run(
        "replay",
        &format!(
            "replay {} frames of the eval run with d1",
            cfg.replay_frames
        ),
        || replay_stage(&layout, cfg.replay_frames, common),
    )?;
    // 12. pictures
    runner.run(
        "pictures",
        &format!("pictures v2, {} samples", cfg.sample_frames),
        || pictures_stage(&layout, cfg.sample_frames, common),
    )?;

    let figures = report::collect(
        &layout,
        &cfg,
        &world_path,
        &runner.records,
        args.build_seconds,
    )?;
    // The library stages as the commands that do the same by hand.
    let mut plan = format!("trackletmapper plan --map {}", s(&layout.map("d1")));
    for r in &figures.routes {
        plan.push_str(&format!(
            " --route {:.2},{:.2}:{:.2},{:.2}",
            r.start[0], r.start[1], r.goal[0], r.goal[1]
        ));
    }
    plan.push_str(&format!(" --out {}", s(&layout.plan_dir())));
    commands.push(("plan".into(), plan));
    commands.push(("route safety".into(), eval_routes.text()));
    commands.push((
        "replay (every frame; the demo streams the first ones)".into(),
        format!(
            "trackletmapper-board --port 7878 &\ntrackletmapper coproc --connect 127.0.0.1:7878 {} --model {}",
            s(&layout.eval_run()),
            s(&layout.model("d1"))
        ),
    ));
    let md = report::markdown(&figures, &commands);
    let out = &layout.out;
    trackletmapper::fsutil::write_bytes_atomic(
        &out.join("report.json"),
        &serde_json::to_vec_pretty(&figures)?,
    )?;
    trackletmapper::fsutil::write_bytes_atomic(&out.join("report.md"), md.as_bytes())?;
    trackletmapper::fsutil::write_bytes_atomic(
        &out.join("report.html"),
        html::to_html("TrackletMapper demo report", &md).as_bytes(),
    )?;
    println!(
        "\n{:<14} {:>9} {:>15}  this run",
        "stage", "wall (s)", "peak RSS (MiB)"
    );
    for st in &figures.stages {
        println!(
            "{:<14} {:>9.1} {:>15.0}  {}",
            st.name,
            st.seconds,
            st.peak_rss_mib,
            if st.skipped_this_run {
                "skipped (complete)"
            } else {
                "ran"
            }
        );
    }
    println!(
        "{:<14} {:>9.1} {:>15.0}",
        "total", figures.total_seconds, figures.peak_rss_mib
    );
    println!();
    for g in &figures.goals {
        println!(
            "{} {}: {}",
            if g.pass { "✓" } else { "✗" },
            g.goal,
            g.measured
        );
    }
    println!(
        "report: {} (+ report.html, report.json)",
        out.join("report.md").display()
    );
    Ok(())
}

/// A training stage. Its checkpoint is resumed only when it is this stage's own: nothing
/// upstream ran in this invocation and the stage never completed with other inputs.
fn train_stage(
    runner: &mut StageRunner,
    layout: &Layout,
    name: &str,
    c: &Command,
    common: &CommonArgs,
) -> anyhow::Result<()> {
    let stage = name.replace(' ', "-");
    let model = name.trim_start_matches("train ");
    let stale = runner.upstream_ran() || runner.marker_path(&stage).exists();
    let ckpt = layout.model(model).with_extension("ckpt");
    runner.run(&stage, &c.text(), || {
        if !cfg!(feature = "train") {
            bail!("demo: training needs the `train` feature: build with `cargo build --release -p trackletmapper --features train` (or run `bash scripts/demo.sh`)");
        }
        if stale && ckpt.exists() {
            std::fs::remove_dir_all(&ckpt).with_context(|| {
                format!("{}: cannot remove the stale checkpoint", ckpt.display())
            })?;
        }
        c.run(common)
    })
}

fn plan_stage(layout: &Layout, n: usize) -> anyhow::Result<()> {
    let dir = layout.map("d1");
    let bev = BevMap::read(&dir.join(files::BEV_TOML), &dir.join(files::BEV_TRAIN_IDS))?;
    let pairs = routes::pick_routes(&bev, n);
    if pairs.is_empty() {
        bail!(
            "{}: no observed sidewalk cell with sidewalk all around: no route to plan",
            dir.display()
        );
    }
    let requests: Vec<RouteRequest> = pairs
        .iter()
        .map(|&(start, goal)| RouteRequest { start, goal })
        .collect();
    let report = plan_routes(
        &MapSource::Pipeline(dir.clone()),
        &requests,
        &PlanSettings::default(),
        &layout.plan_dir(),
    )?;
    for r in &report.routes {
        println!(
            "route ({:.1}, {:.1}) -> ({:.1}, {:.1}): {:?}, {:.1} m",
            r.start[0], r.start[1], r.goal[0], r.goal[1], r.status, r.length_m
        );
    }
    Ok(())
}

fn replay_stage(layout: &Layout, frames: usize, common: &CommonArgs) -> anyhow::Result<()> {
    let b = common.bar(0, "replay");
    let mut progress = |done: usize, total: usize| {
        b.set_length(total as u64);
        b.set_position(done as u64);
    };
    let summary = replay::replay(
        &layout.eval_run(),
        &layout.model("d1"),
        frames,
        &mut progress,
    )?;
    b.finish_and_clear();
    println!(
        "replayed {} frames: {} of {} plans equal, map {}, {:.1} frames/s, {} bytes sent",
        summary.frames,
        summary.plans_equal,
        summary.plans,
        if summary.map_equal {
            "equal"
        } else {
            "differs"
        },
        summary.frames_per_second,
        summary.session.link.bytes_sent
    );
    trackletmapper::fsutil::write_bytes_atomic(
        &layout.replay_json(),
        &serde_json::to_vec_pretty(&summary)?,
    )?;
    Ok(())
}

fn pictures_stage(layout: &Layout, samples: usize, common: &CommonArgs) -> anyhow::Result<()> {
    let dir = layout.pictures_dir();
    std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let mut list: Vec<Picture> = Vec::new();
    let b = common.bar(0, "pictures");

    // Each model's prediction beside ground truth, held-out frames.
    let eval = Recording::open(layout.eval_run())?;
    let mut models = MODELS
        .iter()
        .map(|m| Segmenter::load(&layout.model(m), None, None, 0))
        .collect::<Result<Vec<_>, _>>()?;
    let train = Recording::open(layout.train_run())?;
    let overlay_frames = pictures::overlay_frames(&train);
    let frames = pictures::spread(eval.camera_times.len(), samples);
    let labelled: Vec<usize> = pictures::spread(overlay_frames.len(), samples)
        .into_iter()
        .filter_map(|k| overlay_frames.get(k).copied())
        .collect();
    b.set_length((frames.len() + labelled.len() + 2) as u64);
    for &i in &frames {
        let img = pictures::prediction_strip(&eval, &mut models, i)?;
        let name = format!("pictures/predictions_{i:06}.png");
        pictures::write_png(&layout.out.join(&name), &img)?;
        list.push(Picture {
            path: name,
            caption: format!("Held-out frame {i}: camera | ground truth | ego model | D0 model | D1 model (class colours: road blue, sidewalk yellow, crossing green, obstacle red, unknown black)"),
        });
        b.inc(1);
    }
    // D0 and D1 labels of training frames.
    for &i in &labelled {
        let img = pictures::label_strip(&train, i)?;
        let name = format!("pictures/labels_{i:06}.png");
        pictures::write_png(&layout.out.join(&name), &img)?;
        list.push(Picture {
            path: name,
            caption: format!("Training frame {i}: camera | D0 labels (ego + tracklets + obstacles) | D1 labels (map reprojection) | ground truth"),
        });
        b.inc(1);
    }
    // BEV maps on the ground-truth raster.
    let mut maps = Vec::new();
    for m in ["d0", "d1"] {
        let d = layout.map(m);
        maps.push(BevMap::read(
            &d.join(files::BEV_TOML),
            &d.join(files::BEV_TRAIN_IDS),
        )?);
    }
    let img = pictures::bev_strip(&train, &maps, 480)?;
    pictures::write_png(&dir.join("bev.png"), &img)?;
    list.push(Picture {
        path: "pictures/bev.png".into(),
        caption: "BEV, north up, cut to the observed area: ground-truth map | map of the D0 model | map of the D1 model (black: not ground / unobserved)".into(),
    });
    b.inc(1);
    // The mesh D1 was rendered from.
    let mesh = trackletmapper::mesh::ply::read_ply(&layout.map("d0").join("mesh.ply"))?;
    let img = pictures::render_mesh(&mesh, 900);
    pictures::write_png(&dir.join("mesh.png"), &img)?;
    list.push(Picture {
        path: "pictures/mesh.png".into(),
        caption: format!(
            "The semantic mesh of the D0 map ({} vertices, {} faces) from above, shaded by slope (light from the north-west)",
            mesh.positions.len(),
            mesh.faces.len()
        ),
    });
    b.inc(1);
    list.push(Picture {
        path: "plan/routes.png".into(),
        caption:
            "Costmap of the D1 map with the planned routes (magenta; starts white, goals cyan)"
                .into(),
    });
    b.finish_and_clear();
    trackletmapper::fsutil::write_bytes_atomic(
        &dir.join("pictures.json"),
        &serde_json::to_vec_pretty(&list)?,
    )?;
    Ok(())
}
