//! Every option and argument of every binary has a help text, and every binary
//! answers `--version`. The binaries of the other crates sit beside this crate's in the target
//! folder (`cargo test --workspace` builds them all); one that is missing is skipped with a line.

use std::path::PathBuf;
use std::process::Command;

fn binary(name: &str) -> Option<PathBuf> {
    let path = PathBuf::from(env!("CARGO_BIN_EXE_ronet-train")).with_file_name(name);
    if path.is_file() {
        Some(path)
    } else {
        eprintln!(
            "skipped: {} not built (run cargo test --workspace)",
            path.display()
        );
        None
    }
}

/// The options and arguments of a clap help text that have no text: an entry line (`  --out
/// <OUT>`, `  -h, --help`, `  <ROOT>`) with nothing after it and no indented line below it.
fn undocumented(help: &str) -> Vec<String> {
    let lines: Vec<&str> = help.lines().collect();
    let mut missing = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let entry = line.trim_start();
        let indent = line.len() - entry.len();
        // `--out`, `-h, --help`, `<ROOT>`; not a possible value (`- flex: ...`).
        let flag = entry.starts_with("--")
            || (entry.starts_with('-')
                && entry[1..].starts_with(|c: char| c.is_ascii_alphabetic()));
        let is_entry = indent > 0 && (flag || entry.starts_with('<'));
        if !is_entry {
            continue;
        }
        let inline = entry.split("  ").skip(1).any(|t| !t.trim().is_empty());
        let below = lines.get(i + 1).is_some_and(|next| {
            next.len() - next.trim_start().len() > indent && !next.trim().is_empty()
        });
        if !inline && !below {
            missing.push(entry.to_owned());
        }
    }
    missing
}

#[test]
fn every_option_of_every_binary_has_a_help_text() {
    let commands: [(&str, &[&str]); 9] = [
        ("ronet-train", &[]),
        ("quickstart", &[]),
        ("ronet-eval", &[]),
        ("ronet-data", &[]),
        ("ronet-data", &["synth"]),
        ("ronet-data", &["inspect"]),
        ("ronet-model", &[]),
        ("ronet-model", &["import"]),
        ("ronet-model", &["parity"]),
    ];
    let mut checked = 0;
    for (name, sub) in commands {
        let Some(bin) = binary(name) else { continue };
        let out = Command::new(&bin).args(sub).arg("--help").output().unwrap();
        assert!(out.status.success(), "{name} {sub:?} --help failed");
        let help = String::from_utf8_lossy(&out.stdout);
        let missing = undocumented(&help);
        assert!(
            missing.is_empty(),
            "{name} {sub:?}: no text for {missing:?}\n{help}"
        );
        if sub.is_empty() {
            let version = Command::new(&bin).arg("--version").output().unwrap();
            assert!(
                version.status.success() && String::from_utf8_lossy(&version.stdout).contains("0."),
                "{name} --version"
            );
        }
        checked += 1;
    }
    eprintln!("{checked} help texts checked");
}

#[test]
fn the_checker_finds_an_option_without_text() {
    let help = "Options:\n      --out <OUT>\n      --seed <SEED>  Seed\n  -h, --help\n          Print help\n";
    assert_eq!(undocumented(help), ["--out <OUT>"]);
}

/// A reader that stops reading (`… | head`, `… | grep -q`) is not an error: a binary whose stdout is
/// a closed pipe exits with success and no panic. (CI's `--summary --json | grep -q` failed on this.)
#[test]
fn a_binary_writing_into_a_closed_pipe_exits_with_success() {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/synth.toml");
    let commands: [(&str, &[&str]); 4] = [
        ("ronet-train", &["--config", config, "--summary", "--json"]),
        ("ronet-train", &["--config", config, "--summary"]),
        ("ronet-model", &["config", "--preset", "paper"]),
        ("ronet-model", &["summary", "--preset", "tiny"]),
    ];
    for (name, args) in commands {
        let Some(bin) = binary(name) else { continue };
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let out = Command::new(&bin)
            .args(args)
            .stdout(writer)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success() && !stderr.contains("panicked"),
            "{name} {args:?} into a closed pipe: {}\n{stderr}",
            out.status
        );
    }
}
