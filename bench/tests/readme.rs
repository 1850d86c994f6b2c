//! The README's `bench` command lines against the binary: every `bench ...` line of its
//! code blocks (with its indented continuation lines) and every one-line inline `bench ...`
//! span names an existing subcommand, and each `--flag` it shows is in that
//! subcommand's `--help`. So a flag documented but missing, or renamed in the code and
//! not in the docs, fails here.

use std::collections::BTreeMap;
use std::process::Command;

const BENCH: &str = env!("CARGO_BIN_EXE_bench");

/// The documented command lines, each with the README line it starts on.
fn documented_lines(readme: &str) -> Vec<(usize, String)> {
    let mut found = Vec::new();
    let mut in_block = false;
    let mut current: Option<(usize, String)> = None;
    for (i, line) in readme.lines().enumerate() {
        let number = i + 1;
        if line.trim_start().starts_with("```") {
            in_block = !in_block;
            found.extend(current.take());
            continue;
        }
        if in_block {
            if line.starts_with("bench ") {
                found.extend(current.take());
                current = Some((number, line.to_string()));
            } else if line.starts_with(' ') && current.is_some() {
                if let Some((_, text)) = &mut current {
                    text.push(' ');
                    text.push_str(line.trim());
                }
            } else {
                found.extend(current.take());
            }
        } else {
            for span in line.split('`').skip(1).step_by(2) {
                if span.starts_with("bench ") {
                    found.push((number, span.to_string()));
                }
            }
        }
    }
    found.extend(current);
    found
}

/// The subcommand words (`ecu sim`) and the `--flags` of one command line.
fn parse(line: &str) -> (Vec<String>, Vec<String>) {
    let words: Vec<&str> = line.split_whitespace().skip(1).collect();
    let path = words
        .iter()
        .take_while(|w| {
            w.chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit())
        })
        .map(|w| w.to_string())
        .collect();
    let mut flags = Vec::new();
    for word in &words {
        let mut rest = *word;
        while let Some(at) = rest.find("--") {
            let flag: String = rest[at..]
                .chars()
                .take_while(|c| *c == '-' || c.is_ascii_lowercase() || c.is_ascii_digit())
                .collect();
            if flag.len() > 2 {
                flags.push(flag.clone());
            }
            rest = &rest[at + flag.len().max(2)..];
        }
    }
    (path, flags)
}

fn help(path: &[String]) -> Result<String, String> {
    let out = Command::new(BENCH)
        .args(path)
        .arg("--help")
        .output()
        .expect("run bench");
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

#[test]
fn every_documented_flag_is_in_its_subcommands_help() {
    let readme_path = concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md");
    let readme = std::fs::read_to_string(readme_path).expect("read README.md");
    let lines = documented_lines(&readme);
    assert!(
        lines.len() >= 15,
        "only {} bench command lines found in README.md",
        lines.len()
    );
    let mut helps: BTreeMap<Vec<String>, Result<String, String>> = BTreeMap::new();
    let mut wrong = Vec::new();
    for (number, line) in &lines {
        let (path, flags) = parse(line);
        let text = helps.entry(path.clone()).or_insert_with(|| help(&path));
        match text {
            Err(e) => wrong.push(format!(
                "README.md:{number}: `bench {}` is no subcommand: {e}",
                path.join(" ")
            )),
            Ok(text) => {
                // A group's help lists subcommands, not options: a line with flags on a
                // group stops too early (a heading's `bench dbc` names the group alone).
                if text.contains("\nCommands:\n") && !flags.is_empty() {
                    wrong.push(format!(
                        "README.md:{number}: `bench {}` is a group, not a command",
                        path.join(" ")
                    ));
                }
                for flag in flags {
                    let shown = text.contains(&format!("{flag} "))
                        || text.contains(&format!("{flag}\n"))
                        || text.contains(&format!("{flag}="))
                        || text.contains(&format!("{flag},"));
                    if !shown {
                        wrong.push(format!(
                            "README.md:{number}: `bench {}` has no {flag}",
                            path.join(" ")
                        ));
                    }
                }
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn the_flag_check_sees_a_missing_flag() {
    let (path, flags) = parse("bench ecu sim [MANEUVER] [--no-vdc] [--withhold 0x130:1:2]");
    assert_eq!(path, ["ecu", "sim"]);
    assert_eq!(flags, ["--no-vdc", "--withhold"]);
    let text = help(&path).expect("bench ecu sim --help");
    assert!(text.contains("--no-vdc "));
    assert!(!text.contains("--no-such-flag"));
    let lines = documented_lines(
        "```\nbench run --sim\n          [--out DIR]\n```\n`bench campaign --limit 5` and\n",
    );
    assert_eq!(
        lines,
        [
            (2, "bench run --sim [--out DIR]".to_string()),
            (5, "bench campaign --limit 5".to_string())
        ]
    );
}
