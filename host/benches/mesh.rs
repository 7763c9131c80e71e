//! Mesh benchmarks (issue 12): triangulating ~100k observed cells (a 320 × 320 map with
//! holes and a curb) and 10 Taubin iterations on the result, against
//! `trimesh.smoothing.filter_taubin` on the same mesh, timed by
//! `scripts/reference/bench_taubin_trimesh.py` in the same run (ratio printed; the script
//! also checks that trimesh's result equals ours). Python: `TRACKLETMAPPER_PYTHON`, else
//! `<workspace>/.venv/bin/python`. Run: `cargo bench -p trackletmapper --bench mesh`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::hint::black_box;
use std::io::Write;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use trackletmapper::mesh::{taubin, triangulate, GridFrame, MeshCell, SemanticMesh};
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::testkit::SplitMix64;

const SIDE: i32 = 320;
const ITERATIONS: u32 = 10;

/// 320 × 320 cells around a negative origin, 3 % random holes, a few unobserved blocks,
/// road/sidewalk curb along a diagonal, 1 cm height noise; row-major like a map.
fn cells() -> Vec<MeshCell> {
    let mut rng = SplitMix64::new(12);
    let mut out = Vec::with_capacity((SIDE * SIDE) as usize);
    for r in 0..SIDE {
        for c in 0..SIDE {
            let hole = rng.unit() < 0.03;
            let gap = (c / 40 + r / 40) % 5 == 0 && (c % 40) < 8 && (r % 40) < 6;
            if hole || gap {
                continue;
            }
            let h = if c + r > SIDE { 0.15 } else { 0.0 } + 0.01 * (rng.unit() - 0.5);
            let top = (rng.next_u64() % 4) as usize;
            let probabilities = std::array::from_fn(|k| if k == top { 0.7 } else { 0.1 });
            out.push(MeshCell {
                cell: CellCoord::new(c - SIDE / 2, r - SIDE / 2),
                height_m: h,
                probabilities,
            });
        }
    }
    out
}

const FRAME: GridFrame = GridFrame {
    origin_x: 4510.0,
    origin_y: -220.0,
    cell_size: 0.2,
};

fn fastest(runs: usize, mut f: impl FnMut()) -> (f64, f64) {
    let mut times: Vec<f64> = (0..runs)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    (times[0], times[runs / 2])
}

fn write_raw(path: &std::path::Path, values: impl Iterator<Item = [u8; 8]>) {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    for v in values {
        w.write_all(&v).unwrap();
    }
}

fn bench_mesh(c: &mut Criterion) {
    let cells = cells();
    let mesh = triangulate(&cells, &FRAME).unwrap();
    let (n, m) = (mesh.positions.len(), mesh.faces.len());
    println!("mesh: {} cells -> {n} vertices, {m} faces", cells.len());

    let mut group = c.benchmark_group(format!("mesh_{SIDE}x{SIDE}_with_holes"));
    group.throughput(Throughput::Elements(n as u64));
    group.sample_size(20);
    group.bench_function("triangulate", |b| {
        b.iter(|| black_box(triangulate(black_box(&cells), &FRAME).unwrap()))
    });
    group.bench_function("taubin_10_iterations", |b| {
        b.iter_batched_ref(
            || mesh.clone(),
            |m| taubin(m, 0.5, -0.53, ITERATIONS).unwrap(),
            BatchSize::LargeInput,
        )
    });
    group.bench_function("triangulate_plus_taubin_10", |b| {
        b.iter(|| {
            let mut m = triangulate(black_box(&cells), &FRAME).unwrap();
            taubin(&mut m, 0.5, -0.53, ITERATIONS).unwrap();
            black_box(m)
        })
    });
    group.finish();

    let runs = 20;
    let (tri_min, _) = fastest(runs, || {
        black_box(triangulate(black_box(&cells), &FRAME).unwrap());
    });
    // Our smoothing runs vertex chunks on rayon's pool; trimesh is single-threaded, so time
    // ours both ways.
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut smoothed = SemanticMesh::default();
    let mut time_taubin = |pool: Option<&rayon::ThreadPool>| {
        let mut times = Vec::with_capacity(runs);
        for _ in 0..runs {
            let mut m = mesh.clone(); // fresh input, outside the timer (as in the script)
            let t0 = Instant::now();
            match pool {
                Some(pool) => pool.install(|| taubin(&mut m, 0.5, -0.53, ITERATIONS)),
                None => taubin(&mut m, 0.5, -0.53, ITERATIONS),
            }
            .unwrap();
            times.push(t0.elapsed().as_secs_f64());
            smoothed = black_box(m);
        }
        times.sort_by(f64::total_cmp);
        (times[0], times[runs / 2])
    };
    let (serial_min, serial_med) = time_taubin(Some(&one_thread));
    let (taubin_min, taubin_med) = time_taubin(None);
    println!(
        "ours: triangulate {:.2} ms; taubin x{ITERATIONS}: 1 thread {:.2} ms (median {:.2}), \
         {} threads {:.2} ms (median {:.2}); build+smooth (1 thread) {:.2} ms",
        tri_min * 1e3,
        serial_min * 1e3,
        serial_med * 1e3,
        rayon::current_num_threads(),
        taubin_min * 1e3,
        taubin_med * 1e3,
        (tri_min + serial_min) * 1e3
    );

    let Some(py) = common::python() else {
        println!("no python venv found (set TRACKLETMAPPER_PYTHON): no trimesh reference");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    write_raw(
        &dir.path().join("vertices.f64"),
        mesh.positions.iter().flatten().map(|v| v.to_le_bytes()),
    );
    write_raw(
        &dir.path().join("ours.f64"),
        smoothed.positions.iter().flatten().map(|v| v.to_le_bytes()),
    );
    {
        let mut w =
            std::io::BufWriter::new(std::fs::File::create(dir.path().join("faces.u32")).unwrap());
        for i in mesh.faces.iter().flatten() {
            w.write_all(&i.to_le_bytes()).unwrap();
        }
    }
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scripts/reference/bench_taubin_trimesh.py");
    let out = std::process::Command::new(py)
        .arg(script)
        .arg(dir.path())
        .args([runs.to_string(), ITERATIONS.to_string()])
        .output();
    match out {
        Ok(o) if o.status.success() => {
            for line in String::from_utf8_lossy(&o.stdout).lines() {
                // "trimesh filter_taubin min_s T median_s T maxdiff D"
                let parts: Vec<&str> = line.split_whitespace().collect();
                if parts.len() == 8 && parts[0] == "trimesh" {
                    let tmin: f64 = parts[3].parse().unwrap_or(f64::NAN);
                    let tmed: f64 = parts[5].parse().unwrap_or(f64::NAN);
                    println!(
                        "trimesh filter_taubin x{ITERATIONS} {:.2} ms (median {:.2}), max |trimesh - ours| {} m; \
                         ratio trimesh/ours, taubin only: 1 thread {:.1}x (medians {:.1}x), \
                         all threads {:.1}x (medians {:.1}x); trimesh taubin / our build+smooth (1 thread) {:.1}x",
                        tmin * 1e3,
                        tmed * 1e3,
                        parts[7],
                        tmin / serial_min,
                        tmed / serial_med,
                        tmin / taubin_min,
                        tmed / taubin_med,
                        tmin / (tri_min + serial_min)
                    );
                }
            }
        }
        Ok(o) => println!(
            "trimesh script failed: {}",
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => println!("could not run python: {e}"),
    }
}

criterion_group!(benches, bench_mesh);
criterion_main!(benches);
