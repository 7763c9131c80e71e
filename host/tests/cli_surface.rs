//! The command line's surface, as a user meets it (issue #16): `trackletmapper --help`
//! lists the stages in pipeline order; every stage takes `--threads` and `--quiet`; a user
//! error ends with a non-zero status and exactly one `error:` line, no backtrace.
use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_trackletmapper");

/// The stage subcommands in pipeline order (DESIGN.md §5a), then the helper.
const STAGES: [&str; 15] = [
    "synth",
    "import",
    "detect",
    "annotate",
    "merge-traffic",
    "train",
    "map",
    "merge-maps",
    "reproject",
    "segment",
    "eval",
    "plan",
    "export",
    "coproc",
    "demo",
];

/// Runs the binary without any backtrace request from the environment.
fn run(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .env_remove("RUST_BACKTRACE")
        .env_remove("RUST_LIB_BACKTRACE")
        .output()
        .expect("run trackletmapper")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn help_lists_the_stages_in_pipeline_order_one_line_each() {
    let o = run(&["--help"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    let listed: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .map(|l| {
            let mut parts = l.split_whitespace();
            let name = parts.next().unwrap_or("");
            assert!(parts.next().is_some(), "{name}: no one-line description");
            name
        })
        .collect();
    let mut expected: Vec<&str> = STAGES.to_vec();
    expected.extend(["classes", "help"]);
    assert_eq!(listed, expected, "{text}");
}

#[test]
fn every_stage_takes_threads_and_quiet() {
    let mut commands: Vec<Vec<&str>> = STAGES
        .iter()
        .filter(|s| **s != "import" && **s != "export")
        .map(|s| vec![*s])
        .collect();
    commands.push(vec!["import", "kitti"]);
    commands.push(vec!["import", "bag"]);
    commands.push(vec!["export", "mcap"]);
    for cmd in commands {
        let mut args = cmd.clone();
        args.push("--help");
        let o = run(&args);
        assert!(o.status.success(), "{cmd:?}: {}", stderr(&o));
        let help = stdout(&o);
        for flag in ["--threads <N>", "--quiet"] {
            assert!(help.contains(flag), "{cmd:?} --help lacks {flag}:\n{help}");
        }
    }
}

#[test]
fn a_missing_recording_is_one_error_line_without_backtrace() {
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("no-such-recording");
    let missing = missing.to_str().expect("utf-8 path");
    for args in [
        vec!["annotate", missing],
        vec!["segment", missing, "--model", missing],
        vec!["eval", missing, "--labels", "annotation/d0"],
    ] {
        let o = run(&args);
        assert!(!o.status.success(), "{args:?} succeeded");
        let err = stderr(&o);
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 1, "{args:?}: not one line:\n{err}");
        assert!(lines[0].starts_with("error: "), "{args:?}: {err}");
        assert!(lines[0].contains("no-such-recording"), "{args:?}: {err}");
    }
}

#[test]
fn a_bad_learning_rate_is_refused_before_any_data_is_read() {
    for lr in ["0", "-0.001", "NaN"] {
        let o = run(&[
            "train",
            "no-such-recording",
            "--labels",
            "oracle-d0",
            "--out",
            "never-written.onnx",
            &format!("--lr={lr}"),
        ]);
        assert!(!o.status.success(), "--lr {lr} accepted");
        let err = stderr(&o);
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.starts_with("error: --lr: expected a positive learning rate"),
            "--lr {lr}: {err}"
        );
    }
}

#[test]
fn bad_class_weights_are_refused_with_what_was_expected() {
    for weights in ["balance", "1,1,1", "1,1,1,-1", "0,0,0,0"] {
        let o = run(&[
            "train",
            "no-such-recording",
            "--out",
            "never-written.onnx",
            &format!("--class-weights={weights}"),
        ]);
        assert!(!o.status.success(), "--class-weights {weights} accepted");
        let err = stderr(&o);
        assert!(
            err.contains("--class-weights") && err.contains("expected `balanced` or four"),
            "--class-weights {weights}: {err}"
        );
    }
}

/// A 10 × 10 free map_server map: a stage that runs in milliseconds.
fn free_map(dir: &Path) -> String {
    let mut pgm = b"P5\n10 10\n255\n".to_vec();
    pgm.extend([254u8; 100]);
    std::fs::write(dir.join("m.pgm"), pgm).expect("pgm");
    let yaml = dir.join("m.yaml");
    std::fs::write(
        &yaml,
        "image: m.pgm\nresolution: 1.0\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .expect("yaml");
    yaml.to_str().expect("utf-8 path").to_string()
}

#[test]
fn a_stage_runs_with_threads_and_quiet_and_prints_its_summary() {
    let dir = tempfile::tempdir().expect("tempdir");
    let yaml = free_map(dir.path());
    let out = dir.path().join("plan");
    let out = out.to_str().expect("utf-8 path");
    let o = run(&[
        "plan",
        "--map-server",
        &yaml,
        "--route",
        "1.5,1.5:8.5,8.5",
        "--out",
        out,
        "--threads",
        "1",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("1 routes on a 10 × 10 map"),
        "{}",
        stdout(&o)
    );
    assert_eq!(stderr(&o), "", "--quiet: nothing but errors on stderr");
    assert!(Path::new(out).join("routes.json").is_file());
}
