//! The `ofpid` binary's figures end to end: `simulate --plot` over the whole run, and
//! `ofpid plot` overlaying CSV files and printing their differences.

use ofpid_tests::{ofpid_bin, scratch_dir};
use std::path::Path;
use std::process::{Command, Output};

fn ofpid(dir: &Path, args: &[&str]) -> Output {
    Command::new(ofpid_bin())
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn simulate_plots_the_whole_run_as_svg() {
    let dir = scratch_dir("plot-whole-run");
    let out = ofpid(
        &dir,
        &[
            "simulate",
            "--noise",
            "0",
            "--duration",
            "5",
            "--plot",
            "run.svg",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let svg = std::fs::read_to_string(dir.join("run.svg")).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(200)]);
    assert!(svg.trim_end().ends_with("</svg>"));
    let texts: Vec<&str> = svg
        .split("</text>")
        .filter_map(|chunk| chunk.rsplit_once('>').map(|(_, t)| t.trim()))
        .collect();
    for s in [
        "Position errors, 0-5 s",
        "Input torques, 0-5 s",
        "First 0-2 s",
        "Position error q - q_d [rad]",
        "Input torque [N m]",
        "Time [s]",
    ] {
        assert!(texts.contains(&s), "no {s:?} in {texts:?}");
    }
    // An x tick label at the end of the run, 5 s (the old plots stopped at 2 s).
    assert!(texts.contains(&"5"), "{texts:?}");
    // a named plot is the only figure written (Fig. 1 comes with the out-dir defaults)
    assert!(!dir.join("out/saturation.svg").exists() && !dir.join("out/saturation.png").exists());
}

#[test]
fn simulate_names_a_plot_it_cannot_write() {
    let dir = scratch_dir("plot-cannot-write");
    let out = ofpid(
        &dir,
        &[
            "simulate",
            "--noise",
            "0",
            "--duration",
            "0.1",
            "--plot",
            "/nonexistent/p.png",
        ],
    );
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("/nonexistent/p.png: cannot write: directory /nonexistent does not exist"),
        "{err}"
    );
    let args = [
        "simulate",
        "--noise",
        "0",
        "--duration",
        "0.1",
        "--plot",
        "p.pdf",
    ];
    let out = ofpid(&dir, &args);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("p.pdf: unknown plot format"),
        "{}",
        stderr(&out)
    );
}

/// A CSV like `ofpid simulate`'s (or, with `full = false`, like `ofpid drive`'s: fewer
/// columns, every 2nd sample), with `offset` added to q1.
fn write_csv(path: &Path, offset: f64, full: bool) {
    let mut text = String::from(if full {
        "t,q1,q2,tau1,tau2,e1,e2\n"
    } else {
        "t,q1,q2,tau1,tau2\n"
    });
    let step = if full { 1 } else { 2 };
    for k in (0..=1000).step_by(step) {
        let t = k as f64 * 1e-3;
        let (q1, q2) = (0.5 * t, 1.0 - t);
        text.push_str(&format!("{t},{},{q2},{},{}", q1 + offset, 10.0 * t, -3.0));
        if full {
            text.push_str(&format!(",{},{}", q1 - 0.5, q2 - 1.0));
        }
        text.push('\n');
    }
    std::fs::write(path, text).unwrap();
}

/// `max |diff|` of `column` in the table `ofpid plot` printed.
fn printed_difference(stdout: &str, column: &str) -> f64 {
    let line = stdout
        .lines()
        .find(|l| l.split_whitespace().next() == Some(column))
        .unwrap_or_else(|| panic!("no row {column} in {stdout}"));
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn plot_overlays_csvs_and_prints_their_difference() {
    let dir = scratch_dir("plot-overlay");
    write_csv(&dir.join("sim.csv"), 0.0, true);
    write_csv(&dir.join("bus.csv"), 0.0125, false);
    let out = ofpid(
        &dir,
        &[
            "plot", "sim.csv", "bus.csv", "--out", "cmp.png", "--joint", "1",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        (printed_difference(&text, "q1") - 0.0125).abs() < 1e-9,
        "{text}"
    );
    assert!(printed_difference(&text, "q2") < 1e-12, "{text}");
    assert!(printed_difference(&text, "tau1") < 1e-9, "{text}");
    // e1 is only in sim.csv: not compared.
    assert!(
        !text.lines().any(|l| l.trim_start().starts_with("e1")),
        "{text}"
    );
    assert!(text.contains("common span 0-1 s"), "{text}");
    assert!(
        text.contains("interpolated linearly at the 501 sample times of bus.csv"),
        "{text}"
    );
    let png = std::fs::read(dir.join("cmp.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");

    // The same file twice: identical times, no difference.
    let out = ofpid(&dir, &["plot", "sim.csv", "sim.csv", "--out", "same.svg"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        text.contains("1001 common sample times, compared one to one"),
        "{text}"
    );
    assert_eq!(printed_difference(&text, "e2"), 0.0, "{text}");
    let svg = std::fs::read_to_string(dir.join("same.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("sim.csv"));
}

#[test]
fn plot_refuses_bad_files_in_sentences() {
    let dir = scratch_dir("plot-bad-files");
    write_csv(&dir.join("good.csv"), 0.0, true);
    std::fs::write(dir.join("bad.csv"), "t,q1,q2\n0,1,2\n0.001,1,oops\n").unwrap();
    std::fs::write(dir.join("other.csv"), "t,x\n0,1\n").unwrap();
    for (args, expected) in [
        (
            vec!["plot", "missing.csv"],
            "error: missing.csv: cannot read: No such file or directory",
        ),
        (
            vec!["plot", "good.csv", "bad.csv"],
            "error: bad.csv, line 3: \"oops\" in column q2 is not a number",
        ),
        (
            vec!["plot", "good.csv", "other.csv"],
            "error: good.csv and other.csv have no column in common besides t",
        ),
        (
            vec!["plot", "good.csv", "--joint", "3"],
            "error: --joint 3: no file has a column of joint 3",
        ),
        (
            vec!["plot", "good.csv", "--out", "x.jpg"],
            "error: x.jpg: unknown plot format",
        ),
    ] {
        let out = ofpid(&dir, &args);
        let err = stderr(&out);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.starts_with(expected), "{args:?}: {err}");
        assert!(!err.contains("Os {") && !err.contains("kind:"), "{err}");
    }
}
