//! The loop as it runs (issue 19), through the release binary, on the UR5 example at its
//! `T = 2 ms` with one sample of bus delay:
//!
//! * `gains design` returns gains that are stable at 2 ms (as `gains sampled` confirms), keeps
//!   `T` and the torque limits in the file it writes (and a URDF path that loads from there),
//!   and the simulation of those gains converges with the limits on;
//! * the gains the continuous-time designer alone would give (the first candidate, which the
//!   search now refuses) are reported unstable at 2 ms by `gains check`, with the largest stable
//!   `T`, and their simulation rattles between the torque limits;
//! * the paper's example passes the sampled-data analysis at 1 ms.

use ofpid_tests::{run_expecting, scratch_dir};
use std::path::Path;
use std::process::Output;

fn text(out: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn ur5() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/ur5.toml")
        .display()
        .to_string()
}

/// The numbers in `s`, in order.
fn numbers(s: &str) -> Vec<f64> {
    s.split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == 'e'))
        .filter_map(|w| w.parse().ok())
        .collect()
}

/// `final error rad` per joint and the largest `peak|tau|` of a `simulate` table.
fn table(out: &str) -> (Vec<f64>, Vec<f64>) {
    let rows: Vec<Vec<f64>> = out
        .lines()
        .filter(|l| l.starts_with("noise-free"))
        .map(|l| {
            l.split_whitespace()
                .skip(1)
                .map(|w| w.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    // columns: joint, peak, overshoot, t_s(0.01), t_s(0.001), final error, IAE
    (
        rows.iter().map(|r| r[5].abs()).collect(),
        rows.iter().map(|r| r[1]).collect(),
    )
}

#[test]
fn designed_for_2_ms_the_ur5_gains_are_stable_there_and_converge_within_the_limits() {
    let dir = scratch_dir("sampled-ur5-design");
    let out_dir = dir.join("elsewhere");
    std::fs::create_dir_all(&out_dir).unwrap();
    let file = out_dir.join("g.toml");
    let f = file.display().to_string();
    // 6 joints: the conditions rest on samples (exit 3), the file is written
    let d = run_expecting(
        &[
            "gains",
            "design",
            "--config",
            &ur5(),
            "--no-coulomb",
            "--out",
            &f,
        ],
        &dir,
        3,
    );
    let (_, err) = text(&d);
    assert!(err.contains("wrote"), "{err}");
    let toml = std::fs::read_to_string(&file).unwrap();
    assert!(toml.contains("sample_period = 0.002\n"), "{toml}");
    assert!(
        toml.contains("torque_limit = [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]"),
        "{toml}"
    );
    assert!(toml.contains("position_limits = [-6.2, 6.2]"), "{toml}");
    assert!(
        toml.contains("# Sampled at T = 0.002 s as it runs"),
        "{toml}"
    );
    // stable at its T, as the analysis alone says
    let s = run_expecting(&["gains", "sampled", "--config", &f], &dir, 0);
    let (s, _) = text(&s);
    assert!(s.contains("stable at T = 0.002 s: YES"), "{s}");
    // the simulation converges with the torque limits on: bounded, never at a limit, and the
    // error at 40 s below the error at 6 s on every joint still away from q_d
    let run = |duration: &str| {
        let o = run_expecting(
            &[
                "simulate",
                "--config",
                &f,
                "--noise",
                "0",
                "--no-plots",
                "--no-csv",
                "--duration",
                duration,
            ],
            &dir,
            0,
        );
        table(&text(&o).0)
    };
    let (early, peak) = run("6");
    let (late, _) = run("40");
    let limits = [150.0, 150.0, 150.0, 28.0, 28.0, 28.0];
    for j in 0..6 {
        assert!(peak[j] < limits[j], "joint {}: peak {} N m", j + 1, peak[j]);
        assert!(
            late[j] < early[j] || late[j] < 2e-3,
            "joint {}: {} rad at 6 s, {} rad at 40 s",
            j + 1,
            early[j],
            late[j]
        );
    }
    assert!(late.iter().cloned().fold(0.0, f64::max) < 0.3, "{late:?}");
}

#[test]
fn the_continuous_time_design_alone_is_reported_unstable_at_2_ms_with_the_largest_stable_t() {
    let dir = scratch_dir("sampled-ur5-unstable");
    // no candidate can have 1000 times T of margin: the refusal names the requirement and
    // prints the closest candidate, the wished design itself
    let d = run_expecting(
        &[
            "gains",
            "design",
            "--config",
            &ur5(),
            "--no-coulomb",
            "--period-margin",
            "1000",
        ],
        &dir,
        1,
    );
    let (out, err) = text(&d);
    assert!(out.is_empty(), "no configuration is printed: {out}");
    assert!(
        err.contains(
            "cannot meet stability at the sample period T (with the period margin) at T = 0.002 s"
        ),
        "{err}"
    );
    let line = err
        .lines()
        .find(|l| l.trim_start().starts_with("Kp = ["))
        .unwrap_or_else(|| panic!("{err}"));
    let field = |name: &str| {
        let rest = &line[line.find(&format!("{name} = [")).unwrap() + name.len() + 4..];
        format!("[{}]", &rest[..rest.find(']').unwrap()])
    };
    let lambda = numbers(&line[line.find("lambda = ").unwrap() + 9..])[0];
    let (kp, ki, kd, a) = (field("Kp"), field("Ki"), field("Kd"), field("A = B"));
    // the wrists carry the Kp that (24) asks of every joint: far beyond what 2 ms allows
    assert!(numbers(&kp)[5] > 100.0, "{kp}");
    // the candidate's gains over the example, as `--set` arguments
    let mut gains: Vec<String> = Vec::new();
    for (k, v) in [("kp", &kp), ("ki", &ki), ("kd", &kd), ("a", &a), ("b", &a)] {
        gains.push("--set".into());
        gains.push(format!("controller.{k}={v}"));
    }
    gains.push("--set".into());
    gains.push(format!("controller.lambda={lambda}"));
    let with_gains = |head: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = head.iter().map(|s| s.to_string()).collect();
        v.extend(gains.iter().cloned());
        v
    };
    let args = with_gains(&[
        "gains",
        "check",
        "--config",
        &ur5(),
        "--no-coulomb",
        "--starts",
        "0",
    ]);
    let c = run_expecting(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
        &dir,
        1,
    );
    let (c, _) = text(&c);
    let verdict = c
        .lines()
        .find(|l| l.starts_with("certified at T = 0.002 s: NO (the sampled-data loop is unstable"))
        .unwrap_or_else(|| panic!("{c}"));
    let tmax = numbers(&verdict[verdict.find("largest stable T").unwrap()..])[0];
    assert!(tmax > 1e-5 && tmax < 0.002, "{verdict}");
    assert!(c.contains("UNSTABLE"), "{c}");
    // with the UR5's torque limits on, the unstable loop does not run away: it rattles
    // between the limits, clamped in most samples, and never settles
    let start = c
        .lines()
        .find(|l| l.trim_start().starts_with("configured start"))
        .unwrap_or_else(|| panic!("{c}"));
    assert!(start.contains("not within 0.01 rad at the end"), "{start}");
    let clamped = numbers(&start[start.find("clamped at the torque limit in").unwrap()..])[0];
    assert!(clamped > 1500.0, "{start}");
    // below its largest stable T the same gains are stable
    let half = format!("controller.sample_period={}", 0.5 * tmax);
    let mut args = with_gains(&["gains", "sampled", "--config", &ur5()]);
    args.extend(["--set".to_string(), half]);
    let s = run_expecting(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
        &dir,
        0,
    );
    assert!(text(&s).0.contains(": YES, locally"));
}

#[test]
fn the_papers_example_is_stable_at_1_ms_and_the_check_says_what_is_local() {
    let dir = scratch_dir("sampled-paper");
    let c = run_expecting(
        &["gains", "check", "--preset", "paper", "--starts", "1"],
        &dir,
        1,
    );
    let (c, _) = text(&c);
    assert!(
        c.contains("sampled-data loop at T = 0.001 s (LOCAL: linearised"),
        "{c}"
    );
    assert!(c.contains("stable at T = 0.001 s: YES, locally"), "{c}");
    assert!(c.contains("0 of 2 runs diverge"), "{c}");
    assert!(
        c.contains("the paper's conditions (20)-(24) are for the continuous-time loop"),
        "{c}"
    );
    // NO because the continuous-time conditions fail, not because of sampling
    assert!(c.contains("certified at T = 0.001 s: NO\n"), "{c}");
    // the JSON has every figure
    let j = run_expecting(
        &["gains", "sampled", "--preset", "paper", "--json"],
        &dir,
        0,
    );
    let v: serde_json::Value = serde_json::from_slice(&j.stdout).unwrap();
    assert_eq!(v["sample_period"], 0.001);
    assert_eq!(v["points"].as_array().unwrap().len(), 5);
    let r = v["points"][0]["radius"].as_f64().unwrap();
    assert!(r < 1.0 && r > 0.99, "{r}");
}
