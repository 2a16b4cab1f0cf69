//! Bounded work through the release binary (issue 19): sizes beyond the caps of
//! docs/gains.md ("Bounded work") are refused with a sentence and exit status 2 before
//! anything is allocated (these requests used to allocate 80 to 400 GB and abort, or run for
//! hours: that they now return at all, with the refusal, is the evidence), a settling target
//! the design search cannot meet ends it with exit status 1 and a sentence naming the target
//! and the best design found, and a diverging `ofpid simulate` stops with the divergence
//! named, keeping what ran.

use ofpid_tests::{run_expecting, scratch_dir};
use std::process::Output;

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn oversize_requests_are_refused_with_a_sentence_and_exit_status_2() {
    let dir = scratch_dir("bounded-sizes");
    let cases: &[(&[&str], &str)] = &[
        (
            &["gains", "check", "--points", "100000"],
            "points = 100000: 1.000e10 grid states over the torus",
        ),
        (
            &["gains", "check", "--points", "3000"],
            "points = 3000: 9.000e6 grid states",
        ),
        (
            &["gains", "check", "--samples", "100000000"],
            "samples = 100000000: 1.000e8 random states",
        ),
        (
            &["gains", "design", "--samples", "100000000"],
            "samples = 100000000: 1.000e8 random states",
        ),
        // the runs simulated at T by check (1 + --starts) and design (one per candidate)
        (
            &["gains", "check", "--set", "simulation.duration=1e9"],
            "duration = 1000000000: ",
        ),
        (
            &["gains", "design", "--set", "simulation.duration=1e9"],
            "duration = 1000000000: ",
        ),
        (
            &["gains", "design", "--settle", "1e6"],
            "settle = 1000000: 2.400e10 closed-loop samples",
        ),
        (
            &[
                "gains",
                "tradeoff",
                "--stiffness",
                "155",
                "--duration",
                "1e6",
            ],
            "duration = 1000000: 1.000e9 closed-loop samples",
        ),
        (
            &["gains", "tradeoff", "--substep", "1e-9"],
            "--substep 0.000000001: shorter than sample_period / max_steps",
        ),
        (
            &["gains", "montecarlo", "--substep", "1e-9"],
            "--substep 0.000000001: shorter than sample_period / max_steps",
        ),
        (
            &["gains", "montecarlo", "--substep", "1"],
            "--substep 1: longer than the sample period",
        ),
        (
            &[
                "gains",
                "montecarlo",
                "--runs",
                "100000",
                "--horizon",
                "1e5",
            ],
            "horizon = 100000: 1.000e13 closed-loop samples",
        ),
    ];
    for (args, says) in cases {
        let err = stderr(&run_expecting(args, &dir, 2));
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(
            !err.contains("panicked") && !err.contains("memory allocation"),
            "{err}"
        );
    }
    // `ofpid simulate` refuses a fixed-rk4 substep that would take more than max_steps
    // substeps per period (it used to run without bound)
    let err = stderr(&run_expecting(
        &[
            "simulate",
            "--no-csv",
            "--no-plots",
            "--set",
            "simulation.integrator=fixed-rk4",
            "--set",
            "simulation.substep=1e-9",
        ],
        &dir,
        1,
    ));
    assert!(
        err.contains("[simulation] substep = 0.000000001: shorter than sample_period / max_steps"),
        "{err}"
    );
}

/// `--settle 0.02` asked for a stiffness the sampled loop cannot carry, and the search then
/// simulated a diverging arm for ever. Now: at most 8 designs, exit 1, the target and the best.
#[test]
fn an_unreachable_settling_target_ends_with_exit_1_naming_target_and_best() {
    let dir = scratch_dir("bounded-settle");
    let small = ["--set", "simulation.duration=1"];
    for (target, best) in [
        ("0.02", "the best of"),
        ("0.001", "diverge in simulation at T = 0.001 s"),
    ] {
        let mut a = vec!["gains", "design", "--no-coulomb", "--settle", target];
        a.extend(small);
        let out = run_expecting(&a, &dir, 1);
        let err = stderr(&out);
        assert!(
            err.contains(&format!("--settle {target} s cannot be met: ")) && err.contains(best),
            "{err}"
        );
        assert!(err.contains("Kp + Ki = ["), "{err}");
        assert!(out.stdout.is_empty(), "no configuration is printed");
    }
}

/// Gains far too stiff for T = 1 ms: the run stops with the divergence named (time, joint,
/// value, which bound), exit status 1, and the CSV of what ran.
#[test]
fn a_diverging_simulation_stops_and_keeps_what_ran() {
    let dir = scratch_dir("bounded-diverge");
    let args = [
        "simulate",
        "--no-coulomb",
        "--noise",
        "0",
        "--no-plots",
        "--csv",
        "run.csv",
        "--set",
        "controller.kp=[2500.0, 2500.0]",
        "--set",
        "controller.ki=[97500.0, 97500.0]",
        "--set",
        "controller.kd=[1000.0, 200.0]",
        "--set",
        "controller.a=[500.0, 500.0]",
        "--set",
        "controller.b=[500.0, 500.0]",
    ];
    let out = run_expecting(&args, &dir, 1);
    let err = stderr(&out);
    assert!(
        err.contains("error: case noise-free: the simulation diverged at t = ")
            && (err.contains("error_bound = 1000 rad") || err.contains("max_steps = 100000")),
        "{err}"
    );
    let csv = std::fs::read_to_string(dir.join("run.csv")).unwrap();
    let rows = csv.lines().count() - 1;
    assert!((1..10_001).contains(&rows), "{rows} rows");
    assert!(
        err.contains(&format!("kept what ran ({rows} samples")),
        "{err}"
    );
}

/// A Monte Carlo run that diverges is a run that did not converge, reported as diverged; the
/// study ends normally (it used to end with the error of the first diverging run).
#[test]
fn diverging_monte_carlo_runs_are_reported_not_fatal() {
    let dir = scratch_dir("bounded-montecarlo");
    let out = run_expecting(
        &[
            "gains",
            "montecarlo",
            "--no-coulomb",
            "--gains",
            "config",
            "--set",
            "controller.kp=[1e150, 1e150]",
            "--runs",
            "3",
            "--horizon",
            "1",
        ],
        &dir,
        0,
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("montecarlo: runs=3 converged=0"), "{text}");
    assert_eq!(
        text.matches("diverged: stopped at t = ").count(),
        3,
        "{text}"
    );
}

/// SIGTERM while one sample's integration runs for minutes (the diverging gains above with
/// the step cap and the error bound lifted, so that each sample needs about ten times the
/// integrator steps of the one before): the integrator polls the flag, so the run ends at
/// once with exit status 130 and the complete rows of the samples before.
#[test]
fn sigterm_inside_one_long_sample_ends_the_run() {
    let dir = scratch_dir("bounded-sigterm");
    let child = std::process::Command::new(ofpid_tests::ofpid_bin())
        .args([
            "simulate",
            "--no-coulomb",
            "--noise",
            "0",
            "--no-plots",
            "--csv",
            "run.csv",
            "--set",
            "controller.kp=[2500.0, 2500.0]",
            "--set",
            "controller.ki=[97500.0, 97500.0]",
            "--set",
            "controller.kd=[1000.0, 200.0]",
            "--set",
            "controller.a=[500.0, 500.0]",
            "--set",
            "controller.b=[500.0, 500.0]",
            "--set",
            "simulation.max_steps=1000000000000000",
            "--set",
            "simulation.error_bound=1e300",
        ])
        .current_dir(&dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // the partial CSV exists once the signal handlers are installed and the run started
    let partial = || {
        std::fs::read_dir(&dir).unwrap().flatten().any(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(".run.csv.partial")
        })
    };
    for _ in 0..6000 {
        if partial() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    assert!(partial(), "the run never started");
    // by then (and surely a second later) the run is inside its first long samples
    std::thread::sleep(std::time::Duration::from_secs(1));
    // SAFETY: kill(2) on our own child
    unsafe { libc_kill(child.id() as i32, 15) };
    let out = child.wait_with_output().unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted in case noise-free"), "{err}");
    let csv = std::fs::read_to_string(dir.join("run.csv")).unwrap();
    assert!(csv.lines().count() >= 2, "{csv}");
}

extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, sig: i32) -> i32;
}
