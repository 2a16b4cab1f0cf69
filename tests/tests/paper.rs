//! The paper's example end to end through the `ofpid` binary: the `paper` preset regulates
//! the Table I arm from rest at q = 0 to q_d = [pi/4, pi/2] rad; the CSV trace is checked.
//!
//! Joint 2's integral gain is small (Ki = 15), so its last approach to q_d is the slow mode
//! of the linearised loop, rate `Ki lambda s'(0) / (Kp + Ki + dG2/dq2)` = 15 * 0.01^-0.3 /
//! (155 - 1.29) = 0.388 1/s (time constant 2.6 s). Its error is 1.13e-4 rad at 10 s (the same
//! to 1e-12 with an independent integration of the equations) and falls below 1e-4 rad at
//! about 10.3 s; the frictionless test therefore checks 1e-4 rad on joint 1 at 10 s, on both
//! joints at 11 s, and joint 2's decay rate against that slow mode.

use ofpid_tests::{ofpid_bin, scratch_dir};
use std::process::Command;

/// One CSV row: time (s) and the error `q - q_d` (rad) per joint.
struct Row {
    t: f64,
    e: [f64; 2],
}

/// Runs `ofpid simulate` with `args` and reads back its trace.
fn run(name: &str, args: &[&str]) -> Vec<Row> {
    let dir = scratch_dir(name);
    let csv = dir.join("trace.csv");
    let out = Command::new(ofpid_bin())
        .arg("simulate")
        .args(args)
        .arg("--csv")
        .arg(&csv)
        .arg("--out-dir")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    };
    let (e1, e2) = (col("e1"), col("e2"));
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            Row {
                t: v[0],
                e: [v[e1], v[e2]],
            }
        })
        .collect()
}

fn at(rows: &[Row], t: f64) -> &Row {
    rows.iter()
        .find(|r| (r.t - t).abs() < 1e-9)
        .unwrap_or_else(|| panic!("no sample at {t} s"))
}

#[test]
fn without_friction_it_converges_below_1e_4_rad() {
    let rows = run(
        "paper-no-coulomb",
        &["--no-coulomb", "--noise", "0", "--duration", "11"],
    );
    let (r5, r10, r11) = (at(&rows, 5.0), at(&rows, 10.0), at(&rows, 11.0));
    assert!(r10.e[0].abs() < 1e-4, "joint 1 error at 10 s: {}", r10.e[0]);
    assert!(
        r11.e.iter().all(|e| e.abs() < 1e-4),
        "errors at 11 s: {:?}",
        r11.e
    );
    // Joint 2 decays on the slow mode, not stalled at an offset.
    let rate = (r5.e[1] / r10.e[1]).ln() / 5.0;
    assert!(
        (rate / 0.388 - 1.0).abs() < 0.15,
        "joint 2 decay rate {rate} 1/s"
    );
    assert!(rows
        .iter()
        .filter(|r| r.t >= 5.0)
        .all(|r| r.e[1].abs() <= r5.e[1].abs()));
}

#[test]
fn with_coulomb_friction_it_converges_below_2e_3_rad_by_10_s() {
    let rows = run("paper-coulomb", &["--noise", "0", "--duration", "10"]);
    let last = rows.last().unwrap();
    assert!((last.t - 10.0).abs() < 1e-9);
    assert!(
        last.e.iter().all(|e| e.abs() < 2e-3),
        "errors at 10 s: {:?}",
        last.e
    );
    // As the paper claims, both joints are within 0.01 rad after about a second.
    assert!(rows
        .iter()
        .filter(|r| r.t >= 1.5)
        .all(|r| r.e.iter().all(|e| e.abs() < 0.01)));
}

#[test]
fn with_0_01_rad_noise_it_stays_bounded_after_2_s() {
    let rows = run("paper-noise", &["--noise", "0.01", "--duration", "10"]);
    let worst = rows
        .iter()
        .filter(|r| r.t >= 2.0)
        .flat_map(|r| r.e)
        .map(f64::abs)
        .fold(0.0, f64::max);
    assert!(worst < 0.02, "max |q - q_d| after 2 s: {worst} rad");
    assert!(worst > 0.0);
}
