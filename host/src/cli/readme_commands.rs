//! The README's commands against the real command line: every `trackletmapper …` line of
//! a README code block must parse with [`super::Cli`] (flags, values, required arguments),
//! and every `cargo run … -p PKG --bin BIN -- ARGS` line must name a package and binary of
//! this workspace and flags that binary knows. A README that drifts from the CLI fails
//! `cargo test --bin trackletmapper` instead of a reader's first try.
//!
//! Parsing, not running: the commands need data and minutes; what drifts is their spelling.
//! The README is read at compile time (`include_str!`), so an edit rebuilds the test.

use std::path::Path;

use clap::Parser;

const README: &str = include_str!("../../../README.md");

/// The lines of the README's fenced code blocks, comments and a trailing `&` removed.
fn code_lines(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut in_block = false;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.starts_with("```") {
            in_block = !in_block;
            continue;
        }
        if !in_block || t.starts_with('#') || t.is_empty() {
            continue;
        }
        // A comment starts at a `#` after whitespace (none of our arguments holds one).
        let code = match t.find(" #") {
            Some(k) => &t[..k],
            None => t,
        };
        let code = code.trim().trim_end_matches('&').trim();
        out.push((i + 1, code.to_string()));
    }
    out
}

/// Shell words: whitespace-separated, with '…' and "…" quoting.
fn words(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quote: Option<char> = None;
    let mut any = false;
    for c in line.chars() {
        match (quote, c) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), c) => cur.push(c),
            (None, '\'' | '"') => {
                quote = Some(c);
                any = true;
            }
            (None, c) if c.is_whitespace() => {
                if any || !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                    any = false;
                }
            }
            (None, c) => cur.push(c),
        }
    }
    if any || !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// The problem with one `cargo run` command line, if any.
fn check_cargo_run(root: &Path, argv: &[String]) -> Result<(), String> {
    let (cargo, rest) = match argv.iter().position(|a| a == "--") {
        Some(k) => (&argv[..k], &argv[k + 1..]),
        None => (argv, &[][..]),
    };
    let value_of = |flag: &str| {
        cargo
            .iter()
            .position(|a| a == flag)
            .and_then(|k| cargo.get(k + 1))
            .cloned()
    };
    let package = value_of("-p")
        .or_else(|| value_of("--package"))
        .ok_or("no -p PACKAGE")?;
    let bin = value_of("--bin").unwrap_or_else(|| package.clone());
    if package == "trackletmapper" {
        let mut full = vec!["trackletmapper".to_string()];
        full.extend(rest.iter().cloned());
        return super::Cli::try_parse_from(&full)
            .map(|_| ())
            .map_err(|e| e.to_string());
    }
    // Another workspace binary: its source must know each flag passed to it.
    let manifest = std::fs::read_dir(root)
        .map_err(|e| e.to_string())?
        .flatten()
        .map(|d| d.path().join("Cargo.toml"))
        .find(|m| {
            std::fs::read_to_string(m).is_ok_and(|t| t.contains(&format!("name = \"{package}\"")))
        })
        .ok_or(format!("no workspace package {package}"))?;
    let text = std::fs::read_to_string(&manifest).map_err(|e| e.to_string())?;
    let bin_path = text
        .split("[[bin]]")
        .skip(1)
        .find(|t| t.contains(&format!("name = \"{bin}\"")))
        .and_then(|t| t.split("path = \"").nth(1))
        .and_then(|t| t.split('"').next())
        .ok_or(format!("{}: no [[bin]] {bin}", manifest.display()))?;
    let dir = manifest.parent().unwrap_or(root);
    let source = std::fs::read_to_string(dir.join(bin_path)).map_err(|e| e.to_string())?;
    for flag in rest.iter().filter(|a| a.starts_with("--")) {
        if !source.contains(&format!("\"{flag}\"")) {
            return Err(format!("{bin} does not take {flag}"));
        }
    }
    Ok(())
}

/// Every problem of the README's command lines, as "line N: command: why".
fn problems(readme: &str) -> Vec<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut out = Vec::new();
    for (n, line) in code_lines(readme) {
        let argv = words(&line);
        let verdict = match argv.first().map(String::as_str) {
            Some("trackletmapper") => super::Cli::try_parse_from(&argv)
                .map(|_| ())
                .map_err(|e| e.to_string()),
            Some("cargo") if argv.get(1).is_some_and(|a| a == "run") => {
                check_cargo_run(&root, &argv)
            }
            _ => Ok(()),
        };
        if let Err(why) = verdict {
            // clap's message without its usage, on one line.
            let why = why.split("Usage:").next().unwrap_or("");
            let why = why.split_whitespace().collect::<Vec<_>>().join(" ");
            out.push(format!("line {n}: {line}: {why}"));
        }
    }
    out
}

#[test]
fn every_readme_command_parses() {
    let p = problems(README);
    assert!(
        p.is_empty(),
        "README.md commands that do not parse:\n{}",
        p.join("\n")
    );
}

#[test]
fn the_readme_has_commands_to_check() {
    let n = code_lines(README)
        .iter()
        .filter(|(_, l)| l.starts_with("trackletmapper "))
        .count();
    assert!(
        n >= 10,
        "only {n} trackletmapper commands found in README.md"
    );
}

#[test]
fn a_drifted_command_is_caught() {
    let text = "```sh\ntrackletmapper annotate --no-such-flag rec   # comment\n\
                trackletmapper map rec --out m\n\
                cargo run -p trackletmapper-firmware --bin trackletmapper-board -- --nope &\n\
                trackletmapper classes\n```\n";
    let p = problems(text);
    assert_eq!(p.len(), 3, "{p:?}");
    assert!(p[0].starts_with("line 2: "), "{p:?}");
    assert!(
        p[1].contains("--model"),
        "map without --model or --labels: {p:?}"
    );
    assert!(p[2].contains("--nope"), "{p:?}");
}

#[test]
fn words_split_like_a_shell() {
    assert_eq!(
        words(r#"a 'b c' "d" e''"#),
        vec!["a".to_string(), "b c".into(), "d".into(), "e".into()]
    );
}
