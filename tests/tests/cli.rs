//! The `ofpid` binary end to end: the default job, presets and config-file errors.

use ofpid_tests::{ofpid_bin, scratch_dir};
use std::process::Command;

#[test]
fn the_default_job_writes_metrics_csv_and_plots() {
    let dir = scratch_dir("default-job");
    let out = Command::new(ofpid_bin())
        .arg("simulate")
        .current_dir(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("noise-free") && stdout.contains("noisy") && stdout.contains("IAE"),
        "{stdout}"
    );
    for case in ["noise-free", "noisy"] {
        let csv = std::fs::read_to_string(dir.join("out").join(format!("{case}.csv"))).unwrap();
        let mut lines = csv.lines();
        let header = lines.next().unwrap();
        assert!(header.starts_with("t,q1,q2,tau1,tau2"), "{header}");
        let rows: Vec<Vec<f64>> = lines
            .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
            .collect();
        // One row per 1 ms sample from t = 0 to 10 s.
        assert_eq!(rows.len(), 10_001);
        assert_eq!(rows[0][..3], [0.0, 0.0, 0.0]);
        assert!((rows[1][0] - 0.001).abs() < 1e-12 && (rows[10_000][0] - 10.0).abs() < 1e-9);
        // Without noise, the torque at t = 0 is -(Kp + Ki) dq = 155 q_d for the paper preset.
        if case == "noise-free" {
            assert!(
                (rows[0][3] - 155.0 * std::f64::consts::FRAC_PI_4).abs() < 1e-9,
                "{:?}",
                rows[0]
            );
        }
        let png = std::fs::read(dir.join("out").join(format!("{case}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    }
    assert!(dir.join("out/saturation.png").exists());
}

#[test]
fn a_preset_round_trips_through_config() {
    let dir = scratch_dir("preset-round-trip");
    let out = Command::new(ofpid_bin())
        .args(["preset", "paper-kp150"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("kp = [150.0, 15.0]"), "{text}");
    let path = dir.join("kp150.toml");
    std::fs::write(&path, &text).unwrap();
    let csv = dir.join("run.csv");
    let out = Command::new(ofpid_bin())
        .args(["simulate", "--duration", "0.5", "--noise", "0", "--csv"])
        .arg(&csv)
        .arg("--config")
        .arg(&path)
        .arg("--out-dir")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 502);
}

#[test]
fn a_bad_config_names_the_file_and_the_field() {
    let dir = scratch_dir("bad-config");
    let out = Command::new(ofpid_bin())
        .args(["preset", "paper"])
        .output()
        .unwrap();
    let good = String::from_utf8(out.stdout).unwrap();
    let cases = [
        (
            "negative.toml",
            good.replace("theta6 = 2.288", "theta6 = -2.288"),
            "[plant] theta6",
            "must be finite and >= 0",
        ),
        (
            "typo.toml",
            good.replace("kd = ", "k_d = "),
            "k_d",
            "unknown field",
        ),
        (
            "type.toml",
            good.replace("seed = 1", "seed = \"one\""),
            "[sensor] seed",
            "invalid type",
        ),
    ];
    for (name, text, field, reason) in cases {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let out = Command::new(ofpid_bin())
            .args(["simulate", "--config"])
            .arg(&path)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(
            stderr.contains(name) && stderr.contains(field) && stderr.contains(reason),
            "{name}: {stderr}"
        );
    }
}

/// Runs `ofpid simulate ARGS` noise-free for 0.2 s in `dir` and returns the CSV text.
fn simulate_csv(dir: &std::path::Path, args: &[&str]) -> String {
    let csv = dir.join("run.csv");
    let out = Command::new(ofpid_bin())
        .arg("simulate")
        .args(args)
        .args(["--duration", "0.2", "--noise", "0", "--csv"])
        .arg(&csv)
        .arg("--out-dir")
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read_to_string(&csv).unwrap()
}

#[test]
fn a_partial_file_and_set_change_the_preset_field_by_field() {
    let dir = scratch_dir("partial-config");
    let partial = dir.join("lambda.toml");
    std::fs::write(&partial, "[controller]\nlambda = 0.5\n").unwrap();
    let p = partial.to_str().unwrap();
    let preset = simulate_csv(&dir, &[]);
    let from_file = simulate_csv(&dir, &["--config", p]);
    let from_set = simulate_csv(&dir, &["--set", "controller.lambda=0.5"]);
    // the file's one field changes the run, and --set gives exactly the same change
    assert_ne!(from_file, preset);
    assert_eq!(from_file, from_set);
    // a --set after the file wins; a file over another preset keeps that preset's gains
    let back = simulate_csv(&dir, &["--config", p, "--set", "controller.lambda=1.0"]);
    assert_eq!(back, preset);
    let kp150 = simulate_csv(&dir, &["--preset", "paper-kp150"]);
    let kp150_file = simulate_csv(&dir, &["--preset", "paper-kp150", "--config", p]);
    assert_ne!(kp150_file, kp150);
    assert_ne!(kp150_file, from_file);
}

#[test]
fn a_wrong_joint_count_or_an_empty_file_is_explained() {
    let dir = scratch_dir("joint-count");
    let cases = [
        (
            "three.toml",
            "[controller]\nsetpoint = [0.1, 0.2, 0.3]\n",
            "[controller] setpoint: 3 values given, expected 2",
        ),
        ("empty.toml", "# nothing here\n", "no settings"),
    ];
    for (name, text, want) in cases {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let out = Command::new(ofpid_bin())
            .args(["simulate", "--config"])
            .arg(&path)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name} accepted");
        assert!(stderr.contains(name) && stderr.contains(want), "{stderr}");
    }
}
