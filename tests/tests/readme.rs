//! Every number the README quotes from a command is reproduced by that command: each
//! ```` ```console ```` block of README.md (and of docs/*.md) starts with `$ ofpid ARGS`;
//! this test runs the release binary with ARGS in a scratch directory and compares its
//! standard output with the rest of the block, line by line.

use ofpid_tests::{ofpid_bin, scratch_dir};
use std::path::Path;
use std::process::Command;

/// (file, command line, expected output) of every console block in `text`.
fn console_blocks(file: &str, text: &str) -> Vec<(String, String, Vec<String>)> {
    let mut blocks = Vec::new();
    let mut lines = text.lines();
    while let Some(l) = lines.next() {
        if l.trim() != "```console" {
            continue;
        }
        let body: Vec<&str> = lines.by_ref().take_while(|l| l.trim() != "```").collect();
        let (cmd, out) = body
            .split_first()
            .expect("a console block has a command line");
        let cmd = cmd
            .strip_prefix("$ ofpid ")
            .unwrap_or_else(|| panic!("{file}: a console block starts with `$ ofpid`: {cmd}"));
        blocks.push((
            file.to_string(),
            cmd.to_string(),
            out.iter().map(|l| l.trim_end().to_string()).collect(),
        ));
    }
    blocks
}

#[test]
fn every_console_block_is_reproduced_by_its_command() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut blocks = Vec::new();
    let mut files = vec![root.join("README.md")];
    for e in std::fs::read_dir(root.join("docs")).unwrap().flatten() {
        if e.path().extension().is_some_and(|x| x == "md") {
            files.push(e.path());
        }
    }
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        blocks.extend(console_blocks(&f.display().to_string(), &text));
    }
    assert!(
        blocks.len() >= 2,
        "the README shows the paper's runs with their output"
    );
    for (i, (file, cmd, want)) in blocks.iter().enumerate() {
        let dir = scratch_dir(&format!("readme-{i}"));
        let out = Command::new(ofpid_bin())
            .args(cmd.split_whitespace())
            .current_dir(&dir)
            .output()
            .unwrap();
        let got: Vec<String> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| l.trim_end().to_string())
            .collect();
        assert_eq!(
            got,
            *want,
            "{file}: `ofpid {cmd}` prints (stderr: {})",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
