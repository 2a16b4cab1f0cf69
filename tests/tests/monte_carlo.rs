//! Evidence of global convergence (issue 5): certified gains from `ofpid gains design` on the
//! paper's arm without Coulomb friction (the model of the proof), 200 random initial states
//! (positions on the whole circle, velocities up to 10 rad/s), all converge to
//! |q - q_d| < 1e-3 rad within the horizon. The paper's own gains are run the same way and
//! reported, not asserted. Also: the designed TOML loads in `ofpid simulate --config` and
//! `ofpid gains check --config` certifies it.
//!
//! Runs through the release `ofpid` binary (the Monte Carlo uses both cores via rayon); about
//! 30 s of CPU in total.

use ofpid_tests::{ofpid_bin, scratch_dir};
use std::process::{Command, Output};

fn run(args: &[&str], dir: &std::path::Path) -> Output {
    run_expecting(args, dir, 0)
}

/// Runs `ofpid` and asserts its exit status.
fn run_expecting(args: &[&str], dir: &std::path::Path, code: i32) -> Output {
    let out = Command::new(ofpid_bin())
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run ofpid");
    assert_eq!(
        out.status.code(),
        Some(code),
        "ofpid {args:?}:\nstdout: {}\nstderr: {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn field(line: &str, key: &str) -> f64 {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(key))
        .unwrap_or_else(|| panic!("{key} missing in {line:?}"))
        .parse()
        .unwrap()
}

#[test]
fn certified_gains_converge_from_random_states_and_the_toml_simulates() {
    let dir = scratch_dir("gains-monte-carlo");
    std::fs::write(dir.join("arm.toml"), "[plant]\ncoulomb = false\n").unwrap();
    run(
        &[
            "gains",
            "design",
            "--config",
            "arm.toml",
            "--settle",
            "5",
            "--out",
            "certified.toml",
        ],
        &dir,
    );
    let toml = std::fs::read_to_string(dir.join("certified.toml")).unwrap();
    assert!(
        toml.contains("[controller]") && toml.contains("coulomb = false"),
        "{toml}"
    );

    // The snippet is a configuration `simulate` accepts, and the move settles.
    let out = run(
        &[
            "simulate",
            "--config",
            "certified.toml",
            "--noise",
            "0",
            "--duration",
            "10",
            "--out-dir",
            "sim",
        ],
        &dir,
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("noise-free") && dir.join("sim/noise-free.csv").exists(),
        "{text}"
    );

    // `gains check` certifies it with an independent grid.
    let out = run(
        &[
            "gains",
            "check",
            "--config",
            "certified.toml",
            "--grid",
            "fine",
        ],
        &dir,
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("certified (primary reading: (22) factor 4, (23) with 1/4): YES"),
        "{text}"
    );
    assert!(!text.lines().any(|l| l.starts_with('(')
        && l.contains("FAILS")
        && !l.contains("with 1/2")
        && !l.contains("factor 2")));

    // 200 random initial states, all must converge.
    let out = run(
        &[
            "gains",
            "montecarlo",
            "--gains",
            "config",
            "--config",
            "certified.toml",
            "--runs",
            "200",
            "--seed",
            "7",
            "--max-speed",
            "10",
            "--horizon",
            "150",
            "--tol",
            "1e-3",
            "--require-all",
        ],
        &dir,
    );
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("certified gains:\n{text}");
    let line = text
        .lines()
        .find(|l| l.starts_with("montecarlo:"))
        .expect("summary line");
    assert_eq!(field(line, "runs="), 200.0);
    assert_eq!(field(line, "converged="), 200.0, "{text}");
    assert!(text.contains("slowest converged"), "{text}");

    // The paper's gains: reported only.
    for gains in ["paper", "paper-kp150"] {
        let out = run(
            &[
                "gains",
                "montecarlo",
                "--gains",
                gains,
                "--runs",
                "200",
                "--seed",
                "7",
                "--horizon",
                "150",
                "--tol",
                "1e-3",
            ],
            &dir,
        );
        eprintln!(
            "{gains} gains (reported, not asserted):\n{}",
            String::from_utf8_lossy(&out.stdout)
        );
    }
}

#[test]
fn check_reports_the_papers_gains_as_not_certified() {
    let dir = scratch_dir("gains-check-paper");
    for (preset, c23) in [("paper", "FAILS"), ("paper-kp150", "holds")] {
        // Not certified: exit status 1, and the table is still printed.
        let out = run_expecting(&["gains", "check", "--preset", preset], &dir, 1);
        let text = String::from_utf8_lossy(&out.stdout);
        let row = |name: &str| {
            text.lines()
                .find(|l| {
                    l.starts_with(name)
                        && l[name.len()..]
                            .trim_start()
                            .starts_with(|c: char| c == '-' || c.is_ascii_digit())
                })
                .unwrap_or_else(|| panic!("{name} row missing:\n{text}"))
                .to_string()
        };
        assert!(row("(20)").contains("FAILS"), "{text}");
        assert!(row("(21)").contains("holds"), "{text}");
        assert!(row("(22)").contains("FAILS"), "{text}");
        assert!(row("(23)").contains(c23), "{text}");
        assert!(row("(24)").contains("FAILS"), "{text}");
        assert!(text.contains("): NO"), "{text}");
    }
}
