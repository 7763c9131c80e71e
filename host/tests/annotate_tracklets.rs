//! 3D tracklets against the synthetic world's ground truth (`gt/agents.txt`).
//!
//! The library never reads `gt/`; these tests do: they lift boxes (the ground-truth boxes
//! of `gt/tracks.txt`, or `det.txt` linked into tracks by a greedy IoU linker written
//! here) and measure the horizontal distance to the true agent centre at the same camera
//! time, before (raw lifts) and after outlier rejection and smoothing.
//!
//! * `small_world_tracklets_are_accurate_and_never_too_fast` — runs in CI (seconds).
//! * `default_world_accuracy_report` — `#[ignore]`d: prints the figures for the report on
//!   `out/default` (synth `worlds/default-v1.toml` there first, the one-run world of its
//!   figures; or `$TRACKLETS_EVAL_DATA`):
//!   `cargo test -p trackletmapper --test annotate_tracklets -- --ignored --nocapture`

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use trackletmapper::annotate::tracklets::{
    lift_boxes, lift_tracks, step_feasible, BoxLift, LiftSource, LiftStats, Tracklet3d,
    TrackletConfig,
};
use trackletmapper::recording::{AgentState, Detection, MotClass, Recording};
use trackletmapper::synth::city::City;
use trackletmapper::synth::world::{World, SMALL_WORLD};

/// Agent states keyed by (id, camera time in ms) and by time.
struct Truth {
    by_id: HashMap<(i64, i64), AgentState>,
    by_time: HashMap<i64, Vec<AgentState>>,
}

fn ms(t: f64) -> i64 {
    (t * 1000.0).round() as i64
}

impl Truth {
    fn new(rec: &Recording) -> Truth {
        let mut by_id = HashMap::new();
        let mut by_time: HashMap<i64, Vec<AgentState>> = HashMap::new();
        for a in rec.gt_agents().expect("gt agents") {
            by_id.insert((a.id, ms(a.t)), a.clone());
            by_time.entry(ms(a.t)).or_default().push(a);
        }
        Truth { by_id, by_time }
    }

    fn error(&self, agent: i64, t: f64, x: f64, y: f64) -> Option<f64> {
        let a = self.by_id.get(&(agent, ms(t)))?;
        Some((a.x - x).hypot(a.y - y))
    }

    /// The nearest agent of `class` at time `t`.
    fn nearest(&self, class: MotClass, t: f64, x: f64, y: f64) -> Option<i64> {
        self.by_time
            .get(&ms(t))?
            .iter()
            .filter(|a| a.class == class.id())
            .min_by(|a, b| {
                (a.x - x)
                    .hypot(a.y - y)
                    .total_cmp(&(b.x - x).hypot(b.y - y))
            })
            .map(|a| a.id)
    }
}

/// Track id → agent id: the identity for ground-truth boxes; for linked detections the
/// agent most often nearest to the track's raw lifts.
fn agent_of_tracks(lifts: &[BoxLift], truth: &Truth, identity: bool) -> HashMap<i64, i64> {
    let mut votes: HashMap<i64, HashMap<i64, usize>> = HashMap::new();
    for l in lifts {
        let agent = if identity {
            Some(l.id)
        } else {
            truth.nearest(l.class, l.t, l.x, l.y)
        };
        if let Some(a) = agent {
            *votes.entry(l.id).or_default().entry(a).or_default() += 1;
        }
    }
    votes
        .into_iter()
        .filter_map(|(track, v)| {
            v.into_iter()
                .max_by_key(|&(a, n)| (n, std::cmp::Reverse(a)))
                .map(|(a, _)| (track, a))
        })
        .collect()
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let rank = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

#[derive(Default)]
struct Errors {
    raw: HashMap<(i32, bool), Vec<f64>>, // (class, from lidar)
    smoothed: HashMap<i32, Vec<f64>>,
}

impl Errors {
    fn raw_of(&self, class: MotClass) -> Vec<f64> {
        [true, false]
            .iter()
            .flat_map(|&l| self.raw.get(&(class.id(), l)).cloned().unwrap_or_default())
            .collect()
    }
}

fn measure(lifts: &[BoxLift], tracklets: &[Tracklet3d], truth: &Truth, identity: bool) -> Errors {
    let agent_of = agent_of_tracks(lifts, truth, identity);
    let mut e = Errors::default();
    for l in lifts {
        if let Some(err) = agent_of
            .get(&l.id)
            .and_then(|&a| truth.error(a, l.t, l.x, l.y))
        {
            e.raw
                .entry((l.class.id(), l.source == LiftSource::Lidar))
                .or_default()
                .push(err);
        }
    }
    for tr in tracklets {
        for p in &tr.points {
            if let Some(err) = agent_of
                .get(&tr.id)
                .and_then(|&a| truth.error(a, p.t, p.x, p.y))
            {
                e.smoothed.entry(tr.class.id()).or_default().push(err);
            }
        }
    }
    e
}

fn assert_never_too_fast(tracklets: &[Tracklet3d], cfg: &TrackletConfig) {
    for tr in tracklets {
        let max = cfg.class(tr.class).max_speed_mps;
        for w in tr.points.windows(2) {
            assert!(
                step_feasible(&w[0], &w[1], max),
                "track {} jumps {:.2} m in {:.2} s (max {max} m/s)",
                tr.id,
                (w[1].x - w[0].x).hypot(w[1].y - w[0].y),
                w[1].t - w[0].t
            );
        }
    }
}

/// The ground-truth boxes the detector could have reported (it needs ≥ 25 % visible and
/// ≥ 10 px tall): what a perfect tracker would output.
fn detectable_gt_boxes(rec: &Recording) -> Vec<Detection> {
    rec.gt_tracks()
        .expect("gt tracks")
        .into_iter()
        .filter(|d| d.visibility >= 0.25 && d.height >= 10.0)
        .collect()
}

fn iou(a: &Detection, b: &Detection) -> f64 {
    let x0 = a.left.max(b.left);
    let y0 = a.top.max(b.top);
    let x1 = (a.left + a.width).min(b.left + b.width);
    let y1 = (a.top + a.height).min(b.top + b.height);
    let inter = (x1 - x0).max(0.0) * (y1 - y0).max(0.0);
    let union = a.width * a.height + b.width * b.height - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// A trivial stand-in for ByteTrack: per frame, detections join the track (same class,
/// seen in the last 5 frames) whose last box overlaps them most (IoU ≥ 0.3, greedy);
/// unmatched confident detections start tracks; tracks of fewer than 3 boxes are dropped.
fn greedy_iou_link(dets: &[Detection]) -> Vec<Detection> {
    let mut by_frame: std::collections::BTreeMap<u32, Vec<&Detection>> = Default::default();
    for d in dets {
        by_frame.entry(d.frame).or_default().push(d);
    }
    let mut tracks: Vec<(i64, Detection)> = Vec::new(); // (id, last box)
    let mut out = Vec::new();
    let mut next_id = 1;
    for (frame, ds) in by_frame {
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (ti, (_, last)) in tracks.iter().enumerate() {
            if last.frame + 5 < frame {
                continue;
            }
            for (di, d) in ds.iter().enumerate() {
                let o = iou(last, d);
                if d.class == last.class && o >= 0.3 {
                    pairs.push((o, ti, di));
                }
            }
        }
        pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
        let (mut used_t, mut used_d) = (vec![false; tracks.len()], vec![false; ds.len()]);
        for (_, ti, di) in pairs {
            if used_t[ti] || used_d[di] {
                continue;
            }
            used_t[ti] = true;
            used_d[di] = true;
            let d = Detection {
                id: tracks[ti].0,
                ..ds[di].clone()
            };
            tracks[ti].1 = d.clone();
            out.push(d);
        }
        for (di, d) in ds.iter().enumerate() {
            if !used_d[di] && d.confidence >= 0.4 {
                let d = Detection {
                    id: next_id,
                    ..(*d).clone()
                };
                next_id += 1;
                tracks.push((d.id, d.clone()));
                out.push(d);
            }
        }
    }
    let mut count: HashMap<i64, usize> = HashMap::new();
    for d in &out {
        *count.entry(d.id).or_default() += 1;
    }
    out.retain(|d| count[&d.id] >= 3);
    out
}

fn summary(label: &str, e: &Errors, stats: &LiftStats) {
    for class in [MotClass::Pedestrian, MotClass::Car] {
        let mut raw = e.raw_of(class);
        let mut lidar = e.raw.get(&(class.id(), true)).cloned().unwrap_or_default();
        let mut ray = e.raw.get(&(class.id(), false)).cloned().unwrap_or_default();
        let mut sm = e.smoothed.get(&class.id()).cloned().unwrap_or_default();
        println!(
            "{label:<28} {:<10} raw n={:5} med={:.2} p95={:.2} | lidar n={:5} med={:.2} p95={:.2} | ray n={:4} med={:.2} p95={:.2} | smoothed n={:5} med={:.2} p95={:.2}",
            format!("{class:?}"),
            raw.len(),
            percentile(&mut raw, 0.5),
            percentile(&mut raw, 0.95),
            lidar.len(),
            percentile(&mut lidar, 0.5),
            percentile(&mut lidar, 0.95),
            ray.len(),
            percentile(&mut ray, 0.5),
            percentile(&mut ray, 0.95),
            sm.len(),
            percentile(&mut sm, 0.5),
            percentile(&mut sm, 0.95),
        );
    }
    println!("{label:<28} stats {stats:?}");
}

#[test]
fn small_world_tracklets_are_accurate_and_never_too_fast() {
    let mut world = World::parse(Path::new("worlds/small.toml"), SMALL_WORLD).expect("world");
    world.runs.truncate(1);
    world.runs[0].camera_frames = 24;
    let dir = tempfile::tempdir().expect("tmp");
    trackletmapper::synth::synthesize(&world, dir.path(), &|| {}).expect("synth");
    let rec = Recording::open(dir.path().join("train")).expect("recording");
    let truth = Truth::new(&rec);
    let city = City::generate(&world.city, world.seed);
    let true_ground = |x: f64, y: f64| Some(city.height_at(x, y));
    let no_ground = |_: f64, _: f64| None;
    let cfg = TrackletConfig::default();
    let boxes = detectable_gt_boxes(&rec);
    for (name, ground) in [
        (
            "true ground",
            &true_ground as &(dyn Fn(f64, f64) -> Option<f64> + Sync),
        ),
        ("robot ground", &no_ground),
    ] {
        let (lifts, _) = lift_boxes(&rec, &boxes, ground, &cfg, &|| {}).expect("lift");
        let (tracklets, stats) = lift_tracks(&rec, &boxes, ground, &cfg, &|| {}).expect("lift");
        let e = measure(&lifts, &tracklets, &truth, true);
        summary(name, &e, &stats);
        assert_never_too_fast(&tracklets, &cfg);
        assert_eq!(stats.boxes_in, boxes.len());
        assert!(stats.lifted_lidar > stats.lifted_ground_ray, "{stats:?}");
        // Bounds: ~3x the measured medians (0.11 m raw and smoothed, either ground).
        let mut raw = e.raw_of(MotClass::Pedestrian);
        let mut sm = e.smoothed[&MotClass::Pedestrian.id()].clone();
        assert!(
            raw.len() >= 20 && sm.len() >= 20,
            "{} {}",
            raw.len(),
            sm.len()
        );
        let (raw_med, sm_med) = (percentile(&mut raw, 0.5), percentile(&mut sm, 0.5));
        assert!(
            raw_med < 0.35,
            "{name}: raw pedestrian median {raw_med:.2} m"
        );
        assert!(
            sm_med < 0.3,
            "{name}: smoothed pedestrian median {sm_med:.2} m"
        );
    }
}

/// Prints the accuracy figures of the report on the default world (train and eval runs).
#[test]
#[ignore]
fn default_world_accuracy_report() {
    let root = std::env::var("TRACKLETS_EVAL_DATA")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../out/default").into());
    let world = World::parse(
        Path::new("worlds/default.toml"),
        trackletmapper::synth::world::DEFAULT_WORLD,
    )
    .expect("world");
    let city = City::generate(&world.city, world.seed);
    let true_ground = |x: f64, y: f64| Some(city.height_at(x, y));
    let no_ground = |_: f64, _: f64| None;
    let cfg = TrackletConfig::default();
    for run in ["train", "eval"] {
        let rec = Recording::open(Path::new(&root).join(run)).expect("recording");
        let truth = Truth::new(&rec);
        let gt_boxes = detectable_gt_boxes(&rec);
        let linked = greedy_iou_link(&rec.detections().expect("det.txt"));
        for (boxes_name, boxes, identity) in [
            ("gt boxes", &gt_boxes, true),
            ("det+IoU linker", &linked, false),
        ] {
            for (ground_name, ground) in [
                (
                    "true ground",
                    &true_ground as &(dyn Fn(f64, f64) -> Option<f64> + Sync),
                ),
                ("robot ground", &no_ground),
            ] {
                let (lifts, _) = lift_boxes(&rec, boxes, ground, &cfg, &|| {}).expect("lift");
                let start = Instant::now();
                let (tracklets, stats) =
                    lift_tracks(&rec, boxes, ground, &cfg, &|| {}).expect("lift");
                let secs = start.elapsed().as_secs_f64();
                let e = measure(&lifts, &tracklets, &truth, identity);
                let label = format!("{run} {boxes_name} {ground_name}");
                summary(&label, &e, &stats);
                println!(
                    "{label:<28} lift_tracks {:.1} ms/frame over {} frames ({} threads)",
                    secs * 1000.0 / stats.frames.max(1) as f64,
                    stats.frames,
                    rayon::current_num_threads()
                );
                assert_never_too_fast(&tracklets, &cfg);
            }
        }
    }
}
