//! The newcomer test: ARCHITECTURE.md's code map must name files that exist.
//!
//! A newcomer follows README.md to ARCHITECTURE.md and its "Where to start" recipes. Folds and
//! renames move files; this test fails the moment a path the map names (in backticks, with a
//! `/` in it) no longer exists, and it checks that each of the four recipes issue #16 asks for
//! is there and names files to touch. It also checks the sensor-only rule on the source: no
//! host library code outside `eval`, `recording` and `synth` calls a `gt/` reader.
use std::fs;
use std::path::{Path, PathBuf};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the repository root")
        .to_path_buf()
}

fn read(name: &str) -> String {
    let path = repo_root().join(name);
    fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Backticked spans that look like repository paths: a `/`, no spaces, no `::`, not a URL,
/// no `<placeholder>` or glob. A trailing `/` (a folder) is kept; `{a,b}` alternatives are
/// expanded.
fn backticked_paths(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (i, span) in text.split('`').enumerate() {
        let placeholder = span.contains('<') || span.contains('*');
        if i % 2 == 0
            || span.contains(' ')
            || span.contains("::")
            || span.contains("://")
            || placeholder
        {
            continue;
        }
        if !span.contains('/') || span.starts_with('-') || span.starts_with('/') {
            continue;
        }
        // Only spans rooted in a top-level entry of the repository are paths.
        let first = span.split('/').next().unwrap_or("");
        if !repo_root().join(first).exists() {
            continue;
        }
        out.extend(expand_braces(span));
    }
    out
}

fn expand_braces(span: &str) -> Vec<String> {
    match (span.find('{'), span.find('}')) {
        (Some(a), Some(b)) if a < b => span[a + 1..b]
            .split(',')
            .flat_map(|alt| expand_braces(&format!("{}{}{}", &span[..a], alt, &span[b + 1..])))
            .collect(),
        _ => vec![span.to_string()],
    }
}

/// The body of the `## title` section.
fn section<'a>(text: &'a str, title: &str) -> &'a str {
    let head = format!("## {title}\n");
    let start = text
        .find(&head)
        .unwrap_or_else(|| panic!("ARCHITECTURE.md has no section {title:?}"))
        + head.len();
    let rest = &text[start..];
    &rest[..rest.find("\n## ").unwrap_or(rest.len())]
}

#[test]
fn every_path_the_code_map_names_exists() {
    let text = read("ARCHITECTURE.md");
    let paths = backticked_paths(&text);
    assert!(
        paths.len() > 40,
        "only {} paths found: parser broken?",
        paths.len()
    );
    let missing: Vec<&String> = paths
        .iter()
        .filter(|p| !repo_root().join(p.as_str()).exists())
        .collect();
    assert!(
        missing.is_empty(),
        "ARCHITECTURE.md names paths that do not exist: {missing:?}"
    );
}

#[test]
fn where_to_start_covers_the_four_common_changes() {
    let text = read("ARCHITECTURE.md");
    let body = section(&text, "Where to start");
    for change in [
        "A new sensor input",
        "A new label source",
        "A new map export",
        "A new wire message",
    ] {
        let recipe = body
            .split("\n* ")
            .find(|item| item.contains(change))
            .unwrap_or_else(|| panic!("\"Where to start\" lacks {change:?}"));
        let files: Vec<String> = backticked_paths(recipe)
            .into_iter()
            .filter(|p| repo_root().join(p).is_file())
            .collect();
        assert!(
            files.len() >= 3,
            "{change:?} names too few existing files to touch: {files:?}"
        );
    }
}

#[test]
fn readme_leads_to_the_code_map() {
    assert!(
        read("README.md").contains("ARCHITECTURE.md"),
        "README.md must point a newcomer to ARCHITECTURE.md"
    );
}

/// `file:line` of every line of code (what precedes a `//`) in the `.rs` files under
/// `roots`, skipping the trees in `skip`, that contains one of `needles`.
fn code_lines_containing(roots: &[PathBuf], skip: &[PathBuf], needles: &[&str]) -> Vec<String> {
    let mut found = Vec::new();
    let mut stack = roots.to_vec();
    while let Some(dir) = stack.pop() {
        for entry in fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
            let path = entry.expect("dir entry").path();
            if skip.iter().any(|a| path.starts_with(a)) {
                continue;
            }
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let text = fs::read_to_string(&path).expect("source");
                for (n, line) in text.lines().enumerate() {
                    let code = line.split("//").next().unwrap_or("");
                    if needles.iter().any(|needle| code.contains(needle)) {
                        found.push(format!("{}:{}", path.display(), n + 1));
                    }
                }
            }
        }
    }
    found
}

/// The sensor-only rule, checked on the source: outside `eval/` (whose `truth` module is the
/// one door to `gt/`), `recording/` (the format, which defines the readers) and `synth/`
/// (which writes ground truth), no host library file calls a `Recording::gt_*` reader.
#[test]
fn ground_truth_is_read_only_through_eval() {
    let src = repo_root().join("host/src");
    let offenders = code_lines_containing(
        std::slice::from_ref(&src),
        &["eval", "recording", "synth"].map(|d| src.join(d)),
        &[
            ".gt_labels(",
            ".gt_depth(",
            ".gt_poses(",
            ".gt_tracks(",
            ".gt_agents(",
            ".gt_bev(",
        ],
    );
    assert!(
        offenders.is_empty(),
        "gt/ read outside eval::truth (use crate::eval::truth): {offenders:?}"
    );
}

/// The pipeline stages do not depend on evaluation: ground truth reaches the segmentation
/// code only as a `FrameLabels` that a command (`cli/`) takes from `eval` and passes in.
#[test]
fn pipeline_stages_do_not_use_eval() {
    let src = repo_root().join("host/src");
    let stages = [
        "annotate",
        "track",
        "detect",
        "segment",
        "map",
        "mesh",
        "reproject",
        "plan",
        "coproc",
        "import",
        "kitti",
    ];
    let offenders = code_lines_containing(
        &stages.map(|d| src.join(d)),
        &[],
        &["crate::eval", "trackletmapper::eval"],
    );
    assert!(
        offenders.is_empty(),
        "a pipeline stage uses crate::eval (pass ground truth in as a FrameLabels): {offenders:?}"
    );
}
