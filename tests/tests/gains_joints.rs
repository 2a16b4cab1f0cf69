//! `ofpid gains check` and `ofpid gains design` for robots other than the paper's arm
//! (issue 13), through the release binary:
//!
//! * a six-joint URDF chain: more joints than a grid over the torus affords, so the bounds
//!   are the worst of seeded random states, and every output says so (`NOT CERTIFIED
//!   (estimate)`, exit status 3), with the sample count, the seed and the worst states;
//! * the four-joint `plant-model/data/spatial4.urdf`: its position limits are named as not
//!   used, its undamped joint makes `design` refuse with a sentence, per-joint flags are
//!   counted against its four joints;
//! * the paper's arm written as a URDF (`plant-model/data/arm2.urdf`): two joints, so the
//!   grid is certified and the conditions are those of the arm itself;
//! * `montecarlo` (sharded and merged too) and `tradeoff` run URDF robots of 3 and 4 joints,
//!   reporting every joint and labelling designed gains as estimates; `--gains paper` is
//!   refused for anything but the paper's arm (issue 19).

use ofpid_tests::{run_expecting, scratch_dir};
use std::path::Path;

fn stdout(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// plant-model/data/six.urdf: a made-up six-joint arm, every joint damped, position limits
/// on every other joint (see its header).
fn six_joint_urdf() -> String {
    std::fs::read_to_string(root().join("plant-model/data/six.urdf")).unwrap()
}

/// A configuration of `n` joints for `urdf` with small uniform gains.
fn config(urdf: &str, setpoint: &[f64]) -> String {
    let n = setpoint.len();
    let v = |x: f64| format!("[{}]", vec![format!("{x:?}"); n].join(", "));
    let qd: Vec<String> = setpoint.iter().map(|x| format!("{x:?}")).collect();
    format!(
        "[plant]\nurdf = {urdf:?}\ncoulomb = false\n\n[controller]\nsetpoint = [{}]\n\
kp = {}\nki = {}\nkd = {}\na = {}\nb = {}\n\n[simulation]\ninitial_q = {}\ninitial_dq = {}\n\
duration = 2.0\n",
        qd.join(", "),
        v(20.0),
        v(10.0),
        v(4.0),
        v(50.0),
        v(50.0),
        v(0.0),
        v(0.0)
    )
}

/// The numbers in `[...]` after `prefix` on its line.
fn bracket_after(text: &str, prefix: &str) -> Vec<f64> {
    let rest = text
        .split(prefix)
        .nth(1)
        .unwrap_or_else(|| panic!("{prefix:?} not in {text}"));
    let inner = rest.split(']').next().unwrap();
    inner
        .split(',')
        .map(|x| {
            x.trim()
                .parse()
                .unwrap_or_else(|_| panic!("{x:?} in {rest}"))
        })
        .collect()
}

#[test]
fn six_joint_check_and_design_are_labelled_estimates() {
    let dir = scratch_dir("gains-joints-six");
    std::fs::write(dir.join("six.urdf"), six_joint_urdf()).unwrap();
    let qd = [0.2, 0.4, -0.5, 0.3, 0.2, -0.1];
    std::fs::write(dir.join("six.toml"), config("six.urdf", &qd)).unwrap();

    // weak gains: a condition fails at a sampled state, exit 1, never YES
    let out = stdout(&run_expecting(
        &["gains", "check", "--config", "six.toml"],
        &dir,
        1,
    ));
    assert!(
        out.contains("robot bounds (sampled estimate, NOT a certificate: the worst of 2000 random states on the whole torus [-pi, pi)^6, seed 1"),
        "{out}"
    );
    for what in ["lambda_m(M)", "lambda_M(M)", "C_M"] {
        let q = bracket_after(&out, &format!("worst state found for {what}: q = ["));
        assert_eq!(q.len(), 6, "{what}: {q:?}");
        assert!(q.iter().all(|x| x.abs() <= std::f64::consts::PI), "{q:?}");
    }
    assert!(
        out.contains("position limits (j1 [-2, 2], j3 [-2, 2], j5 [-2, 2] rad) are not used"),
        "{out}"
    );
    let u = bracket_after(&out, "lowest U found at q = [");
    assert_eq!(u.len(), 6, "{out}");
    assert_eq!(bracket_after(&out, "spread of G = [").len(), 6, "{out}");
    assert!(out.contains("(23)/(24) for q_d = [0.2000, 0.4000, -0.5000, 0.3000, 0.2000, -0.1000] rad over all dq (sampled estimate, NOT a certificate"), "{out}");
    assert!(
        out.contains("continuous-time conditions (primary reading: (22) factor 4, (23) with 1/4): NO (a condition fails; some figures are sampled estimates)"),
        "{out}"
    );
    assert!(!out.contains("): YES"), "{out}");

    // design: gains that meet every condition at the sampled states, labelled, exit 3
    let stiff = "300,300,300,300,300,300";
    let d = run_expecting(
        &[
            "gains",
            "design",
            "--config",
            "six.toml",
            "--stiffness",
            stiff,
            "--out",
            "designed.toml",
        ],
        &dir,
        3,
    );
    assert!(
        stderr(&d).contains("NOT CERTIFIED (estimate)"),
        "{}",
        stderr(&d)
    );
    let toml = std::fs::read_to_string(dir.join("designed.toml")).unwrap();
    assert!(
        toml.starts_with("# ofpid gains design: NOT CERTIFIED (estimate)"),
        "{toml}"
    );
    assert!(
        toml.contains("sampled estimate (NOT a certificate), 2000 random states, seed 1"),
        "{toml}"
    );
    assert!(!toml.contains("theta"), "{toml}");
    for j in 1..=6 {
        assert!(toml.contains(&format!("# joint {j}: Kp = ")), "{toml}");
    }

    // checking the designed gains: every condition holds at the samples, still not certified
    let out = stdout(&run_expecting(
        &["gains", "check", "--config", "designed.toml"],
        &dir,
        3,
    ));
    assert!(out.contains("): NOT CERTIFIED (estimate)"), "{out}");
    assert_eq!(out.matches("FAILS").count(), 0, "{out}");
    // every row that rests on the random states says so; (21) involves the gains alone
    for name in ["(20) ", "(22) ", "(23) ", "(23) with 1/2 ", "(24) "] {
        let l = out.lines().find(|l| l.starts_with(name)).unwrap();
        assert!(l.contains(" holds on 2000 samples (estimate) "), "{l}");
    }
    let l21 = out.lines().find(|l| l.starts_with("(21) ")).unwrap();
    assert!(l21.contains(" holds ") && !l21.contains("samples"), "{l21}");
    // ... also with other random states, which the label names
    let out = stdout(&run_expecting(
        &[
            "gains",
            "check",
            "--config",
            "designed.toml",
            "--samples",
            "700",
            "--seed",
            "5",
        ],
        &dir,
        3,
    ));
    assert!(
        out.contains("the worst of 700 random states on the whole torus [-pi, pi)^6, seed 5"),
        "{out}"
    );
    // the worst dq of (24) is a six-joint state
    let line = out.lines().find(|l| l.starts_with("(24) ")).unwrap();
    assert_eq!(bracket_after(line, "worst at dq = [").len(), 6, "{line}");

    // per-joint flags are counted against six joints
    let e = run_expecting(
        &[
            "gains",
            "design",
            "--config",
            "six.toml",
            "--stiffness",
            "300,300",
        ],
        &dir,
        1,
    );
    assert!(
        stderr(&e).contains("--stiffness: 2 values given, expected 6: one per joint"),
        "{}",
        stderr(&e)
    );
}

#[test]
fn spatial4_names_its_limits_and_an_undamped_joint() {
    let dir = scratch_dir("gains-joints-spatial4");
    let urdf = root().join("plant-model/data/spatial4.urdf");
    let urdf = urdf.to_str().unwrap();
    std::fs::write(dir.join("r4.toml"), config(urdf, &[0.3, -0.2, 0.4, 0.1])).unwrap();
    let out = stdout(&run_expecting(
        &["gains", "check", "--config", "r4.toml"],
        &dir,
        1,
    ));
    assert!(
        out.contains("random states on the whole torus [-pi, pi)^4"),
        "{out}"
    );
    assert!(out.contains("j2 [-1.8, 1.8]"), "{out}");
    // the fourth joint has no <dynamics damping>: (20) fails
    let l20 = out.lines().find(|l| l.starts_with("(20) ")).unwrap();
    assert!(l20.contains("FAILS"), "{l20}");
    // a coarse grid fits 4 joints (16^4 states): certified grid bounds
    let out = stdout(&run_expecting(
        &["gains", "check", "--config", "r4.toml", "--points", "16"],
        &dir,
        1,
    ));
    assert!(
        out.contains(
            "robot bounds (certified grid bound: 16^4 grid over the torus, proven margins included)"
        ),
        "{out}"
    );
    // design refuses the undamped joint with a sentence
    let e = run_expecting(&["gains", "design", "--config", "r4.toml"], &dir, 1);
    assert!(stderr(&e).contains("no viscous damping"), "{}", stderr(&e));
    let e = run_expecting(
        &["gains", "check", "--config", "r4.toml", "--qd", "0.1,0.2"],
        &dir,
        2,
    );
    assert!(
        stderr(&e).contains("--qd: 2 positions given, expected 4"),
        "{}",
        stderr(&e)
    );
}

/// The paper's arm as a URDF: two joints, a certified grid, and the same conditions as the
/// arm itself (no closed form is printed, since the URDF has none).
#[test]
fn the_arm_as_a_urdf_is_certified_on_the_grid_like_the_arm() {
    let dir = scratch_dir("gains-joints-arm2");
    let urdf = root().join("plant-model/data/arm2.urdf");
    std::fs::write(
        dir.join("arm2.toml"),
        format!(
            "[plant]\nurdf = {:?}\ncoulomb = false\n",
            urdf.to_str().unwrap()
        ),
    )
    .unwrap();
    let designed = run_expecting(
        &[
            "gains",
            "design",
            "--preset",
            "paper",
            "--no-coulomb",
            "--out",
            "arm.toml",
        ],
        &dir,
        0,
    );
    assert_eq!(stderr(&designed), "ofpid gains design: wrote arm.toml\n");
    let arm = stdout(&run_expecting(
        &["gains", "check", "--config", "arm.toml"],
        &dir,
        0,
    ));
    assert!(arm.contains("): YES"), "{arm}");
    // the same gains on the URDF arm
    let toml = std::fs::read_to_string(dir.join("arm.toml")).unwrap();
    let controller = &toml[toml.find("[controller]").unwrap()..];
    let controller = &controller[..controller[1..]
        .find("\n[")
        .map_or(controller.len(), |i| i + 1)];
    let text = std::fs::read_to_string(dir.join("arm2.toml")).unwrap() + "\n" + controller;
    std::fs::write(dir.join("arm2.toml"), text).unwrap();
    let urdf_out = stdout(&run_expecting(
        &["gains", "check", "--config", "arm2.toml"],
        &dir,
        0,
    ));
    assert!(
        urdf_out.contains("robot bounds (181x181 grid over the torus, proven margins included):"),
        "{urdf_out}"
    );
    assert!(urdf_out.contains("): YES"), "{urdf_out}");
    // every row of the table: the same two sides to a few digits (a URDF chain states the
    // general degree 2 of M in q2 where the arm's closed form has 1, so its margins are a
    // little wider: lambda_M(M) 2.53397 against 2.53341)
    for name in ["(20) ", "(21) ", "(22) ", "(23) ", "(24) "] {
        let row = |out: &str| -> Vec<f64> {
            let l = out.lines().find(|l| l.starts_with(name)).unwrap();
            l.split_whitespace()
                .skip(1)
                .filter_map(|w| w.parse::<f64>().ok())
                .take(3)
                .collect()
        };
        let (a, b) = (row(&arm), row(&urdf_out));
        for (x, y) in a.iter().zip(&b) {
            assert!(
                (x - y).abs() <= 1e-3 * x.abs().max(1.0),
                "{name}: {a:?} vs {b:?}"
            );
        }
    }
}

/// The first three (or `tip`-many) joints of six.urdf in `dir`, as `name`: a URDF robot
/// with small uniform gains.
fn sub_chain(dir: &Path, name: &str, tip: &str, setpoint: &[f64]) {
    std::fs::write(dir.join("six.urdf"), six_joint_urdf()).unwrap();
    let text = config("six.urdf", setpoint).replace(
        "coulomb = false\n",
        &format!("coulomb = false\ntip_link = {tip:?}\n"),
    );
    std::fs::write(dir.join(name), text).unwrap();
}

/// The numbers of every `[...]` after `prefix` on the lines that have it.
fn vectors_after(text: &str, prefix: &str) -> Vec<Vec<f64>> {
    text.lines()
        .filter(|l| l.contains(prefix))
        .map(|l| bracket_after(l, prefix))
        .collect()
}

#[test]
fn montecarlo_runs_a_urdf_robot_and_reports_every_joint() {
    let dir = scratch_dir("gains-joints-mc3");
    sub_chain(&dir, "three.toml", "l2", &[0.3, -0.2, 0.4]);
    let out = run_expecting(
        &[
            "gains",
            "montecarlo",
            "--config",
            "three.toml",
            "--gains",
            "config",
            "--runs",
            "6",
            "--horizon",
            "30",
            "--max-speed",
            "2",
            "--tol",
            "0.01",
            "--jsonl",
            "runs.jsonl",
        ],
        &dir,
        0,
    );
    let text = stdout(&out);
    // the configured gains and setpoint, three of each; states drawn on the 3-torus
    assert_eq!(
        bracket_after(&text, "Kp = ["),
        vec![20.0, 20.0, 20.0],
        "{text}"
    );
    assert_eq!(bracket_after(&text, "q_d = ["), vec![0.3, -0.2, 0.4]);
    assert!(
        text.contains("q0 uniform on [-pi, pi)^3, q0' uniform on [-2, 2]^3 rad/s"),
        "{text}"
    );
    assert!(text.contains("URDF robot of 3 joints"), "{text}");
    // the summary counts what the runs say, and names each reported run's three joints
    let runs: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|r: &serde_json::Value| r["record"] == "run")
        .collect();
    assert_eq!(runs.len(), 6);
    let converged = runs.iter().filter(|r| r["converged"] == true).count();
    assert!(
        text.contains(&format!(
            "montecarlo: runs=6 converged={converged} tol=0.01"
        )),
        "{text}"
    );
    let reported = vectors_after(&text, "q0 = [");
    assert!(!reported.is_empty(), "{text}");
    for q0 in reported.iter().chain(&vectors_after(&text, "q0' = [")) {
        assert_eq!(q0.len(), 3, "{text}");
    }
    for r in &runs {
        assert_eq!(r["q0"].as_array().unwrap().len(), 3);
        assert_eq!(r["dq0"].as_array().unwrap().len(), 3);
    }
    // these gains bring every state of this study to 0.01 rad within 30 s
    assert!(converged > 0, "{text}");
    {
        let slow = text
            .lines()
            .find(|l| l.starts_with("slowest converged: run "))
            .unwrap_or_else(|| panic!("{text}"));
        let index: usize = slow["slowest converged: run ".len()..]
            .split(',')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let q0: Vec<f64> = runs[index]["q0"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let shown = bracket_after(slow, "q0 = [");
        for (a, b) in q0.iter().zip(&shown) {
            assert!((a - b).abs() <= 5e-4, "{slow} vs {q0:?}");
        }
    }

    // designed gains on three joints rest on sampled bounds: the header and the summary say so
    let out = stdout(&run_expecting(
        &[
            "gains",
            "montecarlo",
            "--config",
            "three.toml",
            "--runs",
            "2",
            "--horizon",
            "2",
            "--max-speed",
            "1",
        ],
        &dir,
        0,
    ));
    assert!(
        out.starts_with("ofpid gains montecarlo: designed gains Kp = ["),
        "{out}"
    );
    assert!(
        out.contains("note: NOT CERTIFIED (estimate): the designed gains rest on sampled bounds (sampled estimate (NOT a certificate), 2000 random states, seed 1)"),
        "{out}"
    );
    assert!(
        out.contains("gains: NOT CERTIFIED (estimate): designed on sampled bounds"),
        "{out}"
    );
}

#[test]
fn shards_of_a_four_joint_robot_merge_into_the_unsharded_report() {
    let dir = scratch_dir("gains-joints-shards4");
    sub_chain(&dir, "four.toml", "l3", &[0.3, -0.2, 0.4, 0.1]);
    sub_chain(&dir, "three.toml", "l2", &[0.3, -0.2, 0.4]);
    let mc = |config: &str, extra: &[&str]| -> Vec<String> {
        [
            "gains",
            "montecarlo",
            "--config",
            config,
            "--gains",
            "config",
            "--runs",
            "5",
            "--horizon",
            "2",
            "--max-speed",
            "2",
            "--seed",
            "4",
        ]
        .iter()
        .chain(extra)
        .map(|s| s.to_string())
        .collect()
    };
    let run = |v: Vec<String>, code| {
        let a: Vec<&str> = v.iter().map(String::as_str).collect();
        run_expecting(&a, &dir, code)
    };
    let whole = stdout(&run(mc("four.toml", &["--jsonl", "whole.jsonl"]), 0));
    assert!(whole.contains("montecarlo: runs=5 converged="), "{whole}");
    assert!(whole.contains("[-pi, pi)^4"), "{whole}");
    for k in 0..2 {
        let shard = format!("{k}/2");
        let file = format!("part{k}.jsonl");
        run(mc("four.toml", &["--shard", &shard, "--jsonl", &file]), 0);
    }
    let part = std::fs::read_to_string(dir.join("part1.jsonl")).unwrap();
    assert!(part.contains("\"joints\":4,"), "{part}");
    let merged = run_expecting(
        &[
            "gains",
            "merge",
            "part1.jsonl",
            "part0.jsonl",
            "--jsonl",
            "merged.jsonl",
        ],
        &dir,
        0,
    );
    assert_eq!(stdout(&merged), whole);
    assert_eq!(
        std::fs::read_to_string(dir.join("merged.jsonl")).unwrap(),
        std::fs::read_to_string(dir.join("whole.jsonl")).unwrap()
    );
    // a part of another robot: three joints, or the same four joints with other damping
    run(
        mc("three.toml", &["--shard", "1/2", "--jsonl", "three1.jsonl"]),
        0,
    );
    let e = run_expecting(&["gains", "merge", "part0.jsonl", "three1.jsonl"], &dir, 1);
    assert!(
        stderr(&e).contains("three1.jsonl: a study of 3 joints, not 4 as the first part"),
        "{}",
        stderr(&e)
    );
    assert!(!stdout(&e).contains("montecarlo:"));
    let damped = std::fs::read_to_string(dir.join("four.toml"))
        .unwrap()
        .replace(
            "coulomb = false\n",
            "coulomb = false\ndamping = [2.0, 2.0, 2.0, 2.0]\n",
        );
    std::fs::write(dir.join("damped.toml"), damped).unwrap();
    run(
        mc(
            "damped.toml",
            &["--shard", "1/2", "--jsonl", "damped1.jsonl"],
        ),
        0,
    );
    let e = run_expecting(&["gains", "merge", "part0.jsonl", "damped1.jsonl"], &dir, 1);
    assert!(
        stderr(&e).contains("its gains, robot or setpoint (study) differ"),
        "{}",
        stderr(&e)
    );
}

#[test]
fn tradeoff_of_a_urdf_robot_prints_a_row_per_stiffness_labelled_estimates() {
    let dir = scratch_dir("gains-joints-tradeoff3");
    sub_chain(&dir, "three.toml", "l2", &[0.3, -0.2, 0.4]);
    let out = stdout(&run_expecting(
        &[
            "gains",
            "tradeoff",
            "--config",
            "three.toml",
            "--stiffness",
            "60,60:90:120",
            "--duration",
            "1",
        ],
        &dir,
        0,
    ));
    let lines: Vec<&str> = out.lines().collect();
    assert!(
        lines[0].starts_with("ofpid gains tradeoff: gains designed on sampled bounds (NOT CERTIFIED (estimate)) for q_d = [0.3000, -0.2000, 0.4000] rad"),
        "{out}"
    );
    let head: Vec<&str> = lines[1].split_whitespace().collect();
    assert_eq!(&head[..6], ["K1", "K2", "K3", "Kp1", "Kp2", "Kp3"], "{out}");
    // two rows: 3 stiffnesses, 3 Kp, 3 peaks, 3 + 3 settling times, the verdict
    let rows: Vec<Vec<&str>> = lines[2..4]
        .iter()
        .map(|l| l.split_whitespace().collect())
        .collect();
    for (row, wished) in rows.iter().zip([[60.0; 3], [60.0, 90.0, 120.0]]) {
        assert_eq!(row.len(), 16, "{out}");
        assert_eq!(row[15], "est", "{out}");
        for j in 0..3 {
            let k: f64 = row[j].parse().unwrap();
            assert!(k >= wished[j] - 0.5, "{out}");
        }
    }
    assert!(
        lines[5].starts_with("(est: NOT CERTIFIED (estimate): 3 joints are too many for a grid"),
        "{out}"
    );
    // a row of another length is refused with a sentence
    let e = run_expecting(
        &[
            "gains",
            "tradeoff",
            "--config",
            "three.toml",
            "--stiffness",
            "60:90",
        ],
        &dir,
        1,
    );
    assert!(
        stderr(&e).contains("--stiffness: 60:90 has 2 values, expected 3"),
        "{}",
        stderr(&e)
    );
}

#[test]
fn the_papers_gains_are_refused_for_any_robot_but_the_arm() {
    let dir = scratch_dir("gains-joints-refuse");
    sub_chain(&dir, "three.toml", "l2", &[0.3, -0.2, 0.4]);
    for gains in ["paper", "paper-kp150"] {
        let e = run_expecting(
            &[
                "gains",
                "montecarlo",
                "--config",
                "three.toml",
                "--gains",
                gains,
            ],
            &dir,
            1,
        );
        assert!(
            stderr(&e).contains(&format!(
                "--gains {gains}: the paper's gains are for its two-link arm; this configuration is a URDF robot of 3 joints: use `--gains config`"
            )),
            "{}",
            stderr(&e)
        );
        assert!(stdout(&e).is_empty(), "{}", stdout(&e));
    }
    // two joints are not enough: the paper's arm written as a URDF is another robot
    let urdf = root().join("plant-model/data/arm2.urdf");
    std::fs::write(
        dir.join("arm2.toml"),
        format!("[plant]\nurdf = {:?}\n", urdf.to_str().unwrap()),
    )
    .unwrap();
    let e = run_expecting(
        &[
            "gains",
            "montecarlo",
            "--config",
            "arm2.toml",
            "--gains",
            "paper",
        ],
        &dir,
        1,
    );
    assert!(
        stderr(&e).contains("is a URDF robot of 2 joints: use `--gains config`"),
        "{}",
        stderr(&e)
    );
}

/// One joint of the six-joint chain (`base_link`/`tip_link`): a grid is cheap, so the
/// designed gains are certified and `check` says YES (exit 0).
#[test]
fn one_joint_of_a_urdf_is_certified_on_its_grid() {
    let dir = scratch_dir("gains-joints-one");
    std::fs::write(dir.join("six.urdf"), six_joint_urdf()).unwrap();
    let text = config("six.urdf", &[0.4]).replace(
        "coulomb = false\n",
        "coulomb = false\nbase_link = \"l0\"\ntip_link = \"l1\"\n",
    );
    std::fs::write(dir.join("one.toml"), text).unwrap();
    let d = run_expecting(
        &[
            "gains", "design", "--config", "one.toml", "--out", "d1.toml",
        ],
        &dir,
        0,
    );
    assert_eq!(stderr(&d), "ofpid gains design: wrote d1.toml\n");
    let toml = std::fs::read_to_string(dir.join("d1.toml")).unwrap();
    assert!(
        toml.starts_with("# ofpid gains design: certified by conditions (20)-(24)"),
        "{toml}"
    );
    let out = stdout(&run_expecting(
        &["gains", "check", "--config", "d1.toml"],
        &dir,
        0,
    ));
    assert!(
        out.contains("robot bounds (certified grid bound: 181^1 grid over the torus"),
        "{out}"
    );
    assert!(out.contains("(23) with 1/4): YES"), "{out}");
    assert!(!out.contains("estimate"), "{out}");
}

/// The UR5 example (issue 19): 2000 random `dq` alone see (23) hold; the local search from
/// the worst of them finds it failing near `|dq| = 1.8 rad` (a dense search finds -0.95
/// there), so `check` says FAILS. The gravity gradient is printed, labelled an estimate, with
/// the state where it is largest (a Pinocchio dense search gives 62 N m/rad).
#[test]
fn ur5_example_check_finds_the_23_failure_and_prints_the_gravity_gradient() {
    let dir = scratch_dir("gains-joints-ur5");
    let cfg = root().join("examples/ur5.toml");
    let out = stdout(&run_expecting(
        &["gains", "check", "--config", cfg.to_str().unwrap()],
        &dir,
        1,
    ));
    let l23 = out.lines().find(|l| l.starts_with("(23) ")).unwrap();
    assert!(l23.contains("FAILS"), "{l23}");
    let a23: f64 = l23.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(a23 < -0.5, "{l23}");
    let dq = bracket_after(l23, "worst at dq = [");
    let norm = dq.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert!((1.5..2.1).contains(&norm), "{l23}");
    let g = out
        .lines()
        .find(|l| l.trim_start().starts_with("|dG/dq|_2 = "))
        .unwrap_or_else(|| panic!("{out}"));
    assert!(g.contains("on 2000 samples, an estimate"), "{g}");
    let v: f64 = g.split_whitespace().nth(2).unwrap().parse().unwrap();
    assert!((v - 62.0).abs() < 3.0, "{g}");
    assert_eq!(bracket_after(g, "at q = [").len(), 6, "{g}");
    assert!(!out.contains("safe"), "{out}");

    // the paper's arm: proven bounds, plain verdicts, the gradient as a bound
    let out = stdout(&run_expecting(
        &["gains", "check", "--preset", "paper"],
        &dir,
        1,
    ));
    let g = out
        .lines()
        .find(|l| l.trim_start().starts_with("|dG/dq|_2 <= "))
        .unwrap_or_else(|| panic!("{out}"));
    assert!(g.contains("plus the proven margin"), "{g}");
    assert!(!out.contains("samples"), "{out}");
}
