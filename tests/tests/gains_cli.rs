//! `ofpid gains` through the release binary, as an engineer uses it (issue 14):
//!
//! * a Monte Carlo study split in 4 shards (`--shard K/N --jsonl`) and merged with
//!   `ofpid gains merge` prints the report of one unsharded run; merge refuses a missing or
//!   duplicated shard, a cut part and parts of different studies;
//! * bad flag values (negative ones included) are refused with a sentence and exit status 2;
//! * `--no-coulomb`, `--qd`, `--set` and `--preset` with `--config` change what `design` and
//!   `check` compute;
//! * every figure of the README's "Are the gains certified?" section and of `docs/gains.md`
//!   is what the command shown beside it prints: the test finds the command in the document,
//!   runs it, and compares each number of the row at the precision the document shows.

use ofpid_tests::{run_expecting, scratch_dir};
use std::path::Path;
use std::process::Output;

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs a command line as written in a document (`ofpid ...`), expecting `code`.
fn run_doc(command: &str, dir: &Path, code: i32) -> String {
    let words: Vec<&str> = command.split_whitespace().collect();
    assert_eq!(words[0], "ofpid", "{command}");
    stdout(&run_expecting(&words[1..], dir, code))
}

fn args(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

const MC: [&str; 10] = [
    "gains",
    "montecarlo",
    "--no-coulomb",
    "--gains",
    "paper",
    "--runs",
    "8",
    "--horizon",
    "20",
    "--seed",
];

#[test]
fn four_shards_merged_print_the_report_of_one_run() {
    let dir = scratch_dir("gains-shards");
    let with = |extra: &[&str]| -> Vec<String> {
        MC.iter()
            .chain(["3"].iter())
            .chain(extra.iter())
            .map(|s| s.to_string())
            .collect()
    };
    let whole_args = with(&["--jsonl", "whole.jsonl"]);
    let whole = stdout(&run_expecting(&args(&whole_args), &dir, 0));
    assert!(whole.contains("montecarlo: runs=8 converged=8"), "{whole}");
    for k in 0..4 {
        let shard = format!("{k}/4");
        let file = format!("part-{k}.jsonl");
        let a = with(&["--shard", &shard, "--jsonl", &file]);
        let out = stdout(&run_expecting(&args(&a), &dir, 0));
        assert!(
            out.contains(&format!("montecarlo shard {k}/4: runs=2")),
            "{out}"
        );
    }
    // shard 1 of 4 holds runs 1 and 5, with their own seeds
    let part1 = std::fs::read_to_string(dir.join("part-1.jsonl")).unwrap();
    let records: Vec<serde_json::Value> = part1
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 4, "{part1}");
    assert_eq!(records[0]["record"], "study");
    assert_eq!(records[0]["shard"]["index"], 1);
    assert_eq!(records[0]["spec"]["seed"], 3);
    let indices: Vec<u64> = records[1..3]
        .iter()
        .map(|r| r["index"].as_u64().unwrap())
        .collect();
    assert_eq!(indices, [1, 5]);
    for r in &records[1..3] {
        assert_eq!(r["record"], "run");
        let seed = r["seed"].as_u64().unwrap();
        let index = r["index"].as_u64().unwrap() as usize;
        assert_eq!(seed, ofpid_gains::run_seed(3, index));
        assert_eq!(r["q0"].as_array().unwrap().len(), 2);
        assert_eq!(r["converged"], true);
        assert!(r["settle"].as_f64().unwrap() > 0.0);
        assert!(r["peak_torque"].as_f64().unwrap() > 0.0);
        assert!(r["final_error"].as_f64().unwrap() < 1e-3);
    }
    assert_eq!(records[3]["record"], "end");
    assert_eq!(records[3]["runs"], 2);

    // merged in any order: the same report on stdout, and the same runs, bit for bit
    let merged = run_expecting(
        &[
            "gains",
            "merge",
            "part-2.jsonl",
            "part-0.jsonl",
            "part-3.jsonl",
            "part-1.jsonl",
            "--jsonl",
            "merged.jsonl",
        ],
        &dir,
        0,
    );
    assert_eq!(stdout(&merged), whole);
    assert!(
        stderr(&merged).contains("merged 4 parts"),
        "{}",
        stderr(&merged)
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("merged.jsonl")).unwrap(),
        std::fs::read_to_string(dir.join("whole.jsonl")).unwrap()
    );

    // `--jsonl -`: the records on stdout, the report on stderr
    let out = run_expecting(&args(&with(&["--jsonl", "-"])), &dir, 0);
    assert_eq!(
        stdout(&out),
        std::fs::read_to_string(dir.join("whole.jsonl")).unwrap()
    );
    assert!(stderr(&out).contains("montecarlo: runs=8 converged=8"));
}

#[test]
fn merge_refuses_missing_duplicated_cut_and_mixed_parts() {
    let dir = scratch_dir("gains-merge-refuses");
    let part = |seed: &str, gains: &str, shard: &str, file: &str| {
        let mut a = MC.to_vec();
        a[4] = gains;
        a[6] = "4";
        a[8] = "5";
        a.extend([seed, "--shard", shard, "--jsonl", file]);
        run_expecting(&a, &dir, 0);
    };
    part("3", "paper", "0/2", "a0.jsonl");
    part("3", "paper", "1/2", "a1.jsonl");
    part("4", "paper", "1/2", "seed4.jsonl");
    part("3", "paper-kp150", "1/2", "kp150.jsonl");
    run_expecting(&["gains", "merge", "a0.jsonl", "a1.jsonl"], &dir, 0);
    let refused = |files: &[&str], says: &str| {
        let mut a = vec!["gains", "merge"];
        a.extend(files);
        let out = run_expecting(&a, &dir, 1);
        let err = stderr(&out);
        assert!(err.contains(says), "{files:?}: {err}");
        assert!(!stdout(&out).contains("montecarlo:"), "no report");
    };
    refused(&["a0.jsonl"], "2 of 4 runs are missing (indices 1, 3)");
    refused(
        &["a0.jsonl", "a1.jsonl", "a1.jsonl"],
        "run 1 is in a1.jsonl and again",
    );
    refused(&["a0.jsonl", "seed4.jsonl"], "its settings (spec) differ");
    refused(
        &["a0.jsonl", "kp150.jsonl"],
        "its gains, robot or setpoint (study) differ",
    );
    let text = std::fs::read_to_string(dir.join("a1.jsonl")).unwrap();
    let cut: Vec<&str> = text.lines().take(2).collect();
    std::fs::write(dir.join("cut.jsonl"), cut.join("\n")).unwrap();
    refused(&["a0.jsonl", "cut.jsonl"], "cut.jsonl: incomplete");
    std::fs::write(dir.join("junk.jsonl"), "hello\n").unwrap();
    refused(&["junk.jsonl"], "junk.jsonl:1: not a Monte Carlo record");
    refused(&["nowhere.jsonl"], "nowhere.jsonl: cannot open");
}

#[test]
fn bad_flag_values_are_refused_with_a_sentence_and_exit_status_2() {
    let dir = scratch_dir("gains-bad-flags");
    let cases: &[(&[&str], &str)] = &[
        (
            &["design", "--settle", "-1"],
            "must be a finite number > 0, got -1",
        ),
        (&["design", "--settle", "0"], "must be a finite number > 0"),
        (
            &["design", "--stiffness", "-1,2"],
            "want finite numbers > 0, one per joint",
        ),
        (
            &["design", "--lambda-fraction", "1.5"],
            "strictly between 0 and 1",
        ),
        (&["check", "--points", "-3"], "whole number >= 2"),
        (
            &["montecarlo", "--horizon", "-5"],
            "must be a finite number > 0, got -5",
        ),
        (
            &["montecarlo", "--seed", "-1"],
            "must be a whole number from 0 to",
        ),
        (&["montecarlo", "--runs", "0"], "must be a whole number > 0"),
        (
            &["montecarlo", "--max-speed", "-1"],
            "must be a finite number >= 0",
        ),
        (
            &["montecarlo", "--shard", "4/4", "--jsonl", "x"],
            "0 <= K < N",
        ),
        (
            &["montecarlo", "--shard", "-1/4", "--jsonl", "x"],
            "0 <= K < N",
        ),
        (&["montecarlo", "--shard", "0/4"], "--jsonl"),
        (
            &["tradeoff", "--stiffness", "100,-5"],
            "must be a finite number > 0, got -5",
        ),
        (
            &["tradeoff", "--duration", "-1"],
            "must be a finite number > 0",
        ),
        (&["merge"], "PART.jsonl"),
    ];
    for (args, says) in cases {
        let mut a = vec!["gains"];
        a.extend(args.iter());
        let err = stderr(&run_expecting(&a, &dir, 2));
        assert!(err.contains(says), "{a:?}: {err}");
        assert!(!err.contains("unexpected argument"), "{a:?}: {err}");
    }
    // a count of values that does not match the configuration's joints is known only once
    // it is read: `check` gives 2 for it, `design` 1, with a sentence naming the count
    let err = stderr(&run_expecting(&["gains", "design", "--qd", "1"], &dir, 1));
    assert!(
        err.contains("--qd: 1 position given, expected 2: one per joint"),
        "{err}"
    );
    let err = stderr(&run_expecting(
        &["gains", "check", "--qd", "-pi/4"],
        &dir,
        2,
    ));
    assert!(err.contains("expected 2: one per joint"), "{err}");
    let err = stderr(&run_expecting(
        &["gains", "design", "--torque-limit", "1,2,3"],
        &dir,
        1,
    ));
    assert!(
        err.contains("--torque-limit: 3 values given, expected 2"),
        "{err}"
    );
    // a bad setting names its section and field; `check` gives 2 for it, `design` 1
    let err = stderr(&run_expecting(
        &["gains", "check", "--set", "controller.lambda=-1"],
        &dir,
        2,
    ));
    assert!(err.contains("lambda"), "{err}");
    let err = stderr(&run_expecting(
        &["gains", "design", "--set", "plant.theta7=-1"],
        &dir,
        1,
    ));
    assert!(err.contains("theta7"), "{err}");
}

/// The `# simulated nominal move` line of `gains design --settle`: (settle s, [peak N m]).
fn simulated(toml: &str) -> (f64, [f64; 2]) {
    let line = toml
        .lines()
        .find(|l| l.starts_with("# simulated nominal move"))
        .unwrap_or_else(|| panic!("no simulated line in\n{toml}"));
    let t = numbers(line.split("settles to 0.01 rad in").nth(1).unwrap());
    (t[0], [t[1], t[2]])
}

#[test]
fn no_coulomb_qd_set_and_preset_change_what_design_and_check_compute() {
    let dir = scratch_dir("gains-source-flags");
    // design --settle: the simulated move is on the arm as configured; with Coulomb friction
    // (the presets) the 3 s target is missed: exit 1, a sentence says so, names the best
    // design found and why, and no configuration is printed
    let on = run_expecting(&["gains", "design", "--settle", "3"], &dir, 1);
    let off = run_expecting(
        &["gains", "design", "--settle", "3", "--no-coulomb"],
        &dir,
        0,
    );
    let (t_off, _) = simulated(&stdout(&off));
    assert!(t_off < 3.0, "{t_off}");
    let said = stderr(&on);
    assert!(
        said.contains("--settle 3 s cannot be met: the best of 8 designs")
            && said.contains("settles to 0.01 rad in")
            && said.contains("Coulomb friction"),
        "{said}"
    );
    let best = numbers(said.split("settles to 0.01 rad in").nth(1).unwrap())[0];
    assert!(best > 3.0, "{said}");
    assert!(stdout(&on).is_empty(), "{}", stdout(&on));
    assert!(!stderr(&off).contains("warning"), "{}", stderr(&off));
    assert!(stdout(&off).contains("coulomb = false"));
    // `--coulomb` after `--no-coulomb` wins, as the last of the pair always does
    let back = run_expecting(
        &[
            "gains",
            "design",
            "--settle",
            "3",
            "--no-coulomb",
            "--coulomb",
        ],
        &dir,
        1,
    );
    assert_eq!(stderr(&back), said);

    // design --qd: another setpoint, other gains, written into the configuration
    let base = stdout(&run_expecting(
        &["gains", "design", "--no-coulomb"],
        &dir,
        0,
    ));
    let qd = stdout(&run_expecting(
        &["gains", "design", "--no-coulomb", "--qd", "0.5,-pi/4"],
        &dir,
        0,
    ));
    assert!(qd.contains("q_d = [0.5000, -0.7854] rad"), "{qd}");
    assert!(qd.contains("setpoint = [0.5, -0.7853981633974483]"), "{qd}");
    let kp = |t: &str| {
        t.lines()
            .find(|l| l.starts_with("kp = "))
            .unwrap()
            .to_string()
    };
    assert_ne!(kp(&base), kp(&qd));

    // check --qd: the conditions (23)/(24) are for that setpoint
    let paper = stdout(&run_expecting(&["gains", "check"], &dir, 1));
    let moved = stdout(&run_expecting(
        &["gains", "check", "--qd", "0.5,1"],
        &dir,
        1,
    ));
    assert!(moved.contains("for q_d = [0.5000, 1.0000] rad"), "{moved}");
    let row = |t: &str| {
        t.lines()
            .find(|l| l.starts_with("(23) "))
            .unwrap()
            .to_string()
    };
    assert_ne!(row(&paper), row(&moved));
    // check --no-coulomb: the conditions are for the arm without it, so no note
    let note = "the proof leaves out the Coulomb friction";
    assert!(paper.contains(note));
    let nc = stdout(&run_expecting(&["gains", "check", "--no-coulomb"], &dir, 1));
    assert!(!nc.contains(note), "{nc}");
    // --preset with --config: the file changes the preset; --set comes after the file
    std::fs::write(dir.join("lambda.toml"), "[controller]\nlambda = 0.01\n").unwrap();
    let both = stdout(&run_expecting(
        &[
            "gains",
            "check",
            "--preset",
            "paper-kp150",
            "--config",
            "lambda.toml",
            "--set",
            "controller.kd=[30.0, 15.0]",
        ],
        &dir,
        1,
    ));
    assert!(
        both.contains("Kp = diag(150, 15), Ki = diag(5, 140), Kd = diag(30, 15)")
            && both.contains("lambda = 0.01"),
        "{both}"
    );
}

/// The numbers in `text`, in order: a digit (or `-` before one) not inside a word such as
/// `q0` or `K1`.
fn tokens(text: &str) -> Vec<String> {
    let c: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < c.len() {
        let starts = c[i].is_ascii_digit()
            || (c[i] == '-' && c.get(i + 1).is_some_and(|d| d.is_ascii_digit()));
        let inside_word = i > 0 && (c[i - 1].is_alphanumeric() || c[i - 1] == '.');
        if starts && !inside_word {
            let mut j = i + 1;
            while j < c.len() && (c[j].is_ascii_digit() || c[j] == '.') {
                j += 1;
            }
            let t: String = c[i..j].iter().collect();
            out.push(t.trim_end_matches('.').to_string());
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

fn numbers(text: &str) -> Vec<f64> {
    tokens(text).iter().map(|t| t.parse().unwrap()).collect()
}

/// `shown` (a number as a document writes it) is `actual` rounded to the shown decimals.
fn shows(shown: &str, actual: f64) -> bool {
    let decimals = shown.split_once('.').map_or(0, |(_, d)| d.len());
    let rounded = format!("{actual:.decimals$}");
    rounded == shown || (rounded == format!("-{shown}") && actual.abs() < 1.0)
}

/// Asserts that the numbers of `cell` start with `actual` at the shown precision; `None`
/// stands for a `never` (or `> 120 s`) in the cell, which takes no number.
fn assert_cell(cell: &str, actual: &[Option<f64>], what: &str) {
    let cell = cell.replace('*', "").replace("> 120 s", "never");
    let toks = tokens(&cell);
    let mut t = toks.iter();
    for a in actual {
        match a {
            Some(x) => {
                let shown = t
                    .next()
                    .unwrap_or_else(|| panic!("{what}: too few numbers in {cell:?}"));
                assert!(
                    shows(shown, *x),
                    "{what}: the document shows {shown} in {cell:?}, the command prints {x}"
                );
            }
            None => assert!(cell.contains("never"), "{what}: want never in {cell:?}"),
        }
    }
}

/// The cells of the table row of `doc` that holds `` `command` `` (or `command`), and the
/// row's text.
fn row<'a>(doc: &'a str, command: &str) -> Vec<&'a str> {
    let quoted = format!("`{command}`");
    let line = doc
        .lines()
        .find(|l| l.starts_with('|') && (l.contains(&quoted) || l.contains(command)))
        .unwrap_or_else(|| panic!("no table row with {quoted}"));
    line.trim_matches('|').split('|').map(str::trim).collect()
}

fn section<'a>(doc: &'a str, heading: &str) -> &'a str {
    let start = doc.find(heading).expect("section");
    let rest = &doc[start + heading.len()..];
    &rest[..rest.find("\n## ").unwrap_or(rest.len())]
}

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// The metrics table of `ofpid simulate`: per joint (peak torque, t_s 0.01, t_s 0.001).
fn sim_metrics(out: &str) -> [(f64, Option<f64>, Option<f64>); 2] {
    let row = |j: &str| {
        let l = out
            .lines()
            .find(|l| {
                let w: Vec<&str> = l.split_whitespace().collect();
                w.len() > 5 && w[0] == "noise-free" && w[1] == j
            })
            .unwrap_or_else(|| panic!("no row for joint {j} in\n{out}"));
        let w: Vec<&str> = l.split_whitespace().collect();
        let t = |s: &str| s.parse::<f64>().ok();
        (w[2].parse().unwrap(), t(w[4]), t(w[5]))
    };
    [row("1"), row("2")]
}

/// Asserts that `doc` contains `command` verbatim and returns it, to run.
fn shown<'a>(doc: &str, command: &'a str) -> &'a str {
    assert!(
        doc.contains(command),
        "the document does not show `{command}`"
    );
    command
}

#[test]
fn the_readme_gains_figures_are_what_the_commands_beside_them_print() {
    let dir = scratch_dir("gains-readme-figures");
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let doc = section(&readme, "## Are the gains certified? `ofpid gains`");

    // paper row: simulate for the metrics, check for "no"
    let cells = row(doc, "ofpid simulate --no-coulomb --noise 0");
    let m = sim_metrics(&run_doc(
        shown(doc, "ofpid simulate --no-coulomb --noise 0"),
        &dir,
        0,
    ));
    assert_cell(cells[1], &[Some(m[0].0), Some(m[1].0)], "paper peak");
    assert_cell(cells[2], &[m[0].1], "paper t_s");
    let check = run_doc(shown(doc, "ofpid gains check --preset paper"), &dir, 1);
    assert!(check.contains("): NO") && cells[3] == "no", "{check}");
    // the text's 0.175 N m s and lambda < 0.017
    assert!(check.contains("D = diag(2.288, 0.175) N m s"), "{check}");
    let allows = check.split("(20) allows lambda < ").nth(1).unwrap();
    assert!(shows("0.017", numbers(allows)[0]), "{allows}");
    assert!(doc.contains("only 0.175 N m s") && doc.contains("below 0.017"));

    // the 5 s row: the design's simulated line
    let cmd = shown(doc, "ofpid gains design --no-coulomb --settle 5");
    let cells = row(doc, cmd);
    let (t, peak) = simulated(&run_doc(cmd, &dir, 0));
    assert_cell(cells[1], &[Some(peak[0]), Some(peak[1])], "settle 5 peak");
    assert_cell(cells[2], &[Some(t)], "settle 5 t_s");
    assert_eq!(cells[3], "yes");

    // the paper's stiffness: design, then simulate the file
    let cmd = shown(doc, "ofpid gains design --no-coulomb --out k155.toml");
    let cells = row(doc, cmd);
    run_doc(cmd, &dir, 0);
    let m = sim_metrics(&run_doc(
        shown(doc, "ofpid simulate --config k155.toml --noise 0"),
        &dir,
        0,
    ));
    assert_cell(cells[1], &[Some(m[0].0), Some(m[1].0)], "K = 155 peak");
    assert_cell(cells[2], &[m[0].1], "K = 155 t_s");
    assert_eq!(cells[3], "yes");

    // "All three converge from 200 random initial states"
    for cmd in [
        "ofpid gains montecarlo --no-coulomb --gains paper --seed 7 --horizon 150 --runs 200",
        "ofpid gains montecarlo --no-coulomb --settle 5 --seed 7 --horizon 150 --runs 200",
        "ofpid gains montecarlo --no-coulomb --gains config --config k155.toml --seed 7 --horizon 400 --runs 200",
    ] {
        let out = run_doc(shown(doc, cmd), &dir, 0);
        assert!(out.contains("montecarlo: runs=200 converged=200"), "{cmd}: {out}");
    }
}

#[test]
fn the_figures_of_docs_gains_md_are_what_the_commands_beside_them_print() {
    let dir = scratch_dir("gains-docs-figures");
    let doc = std::fs::read_to_string(root().join("docs/gains.md")).unwrap();

    // The nominal moves: (commands to run first, simulate command).
    let designs = [
        ("ofpid gains design --no-coulomb --out k155.toml", None),
        (
            "ofpid gains design --no-coulomb --settle 10 --out s10.toml",
            Some("1780"),
        ),
        (
            "ofpid gains design --no-coulomb --settle 5 --out s5.toml",
            Some("2223"),
        ),
        (
            "ofpid gains design --no-coulomb --settle 2 --out s2.toml",
            Some("2571"),
        ),
    ];
    for (cmd, k1) in designs {
        run_doc(shown(&doc, cmd), &dir, 0);
        if let Some(k1) = k1 {
            let file = cmd.rsplit(' ').next().unwrap();
            let toml = std::fs::read_to_string(dir.join(file)).unwrap();
            let line = toml.lines().find(|l| l.starts_with("# joint 1:")).unwrap();
            let k = numbers(line.split("Kp + Ki = ").nth(1).unwrap())[0];
            assert!(shows(k1, k), "{cmd}: K1 = {k}");
            assert!(row(&doc, cmd)[0].contains(&format!("K1 = {k1}")));
        }
    }
    for sim in [
        "ofpid simulate --noise 0",
        "ofpid simulate --no-coulomb --noise 0",
        "ofpid simulate --preset paper-kp150 --no-coulomb --noise 0 --duration 120",
        "ofpid simulate --config k155.toml --noise 0",
        "ofpid simulate --config s10.toml --noise 0 --duration 60",
        "ofpid simulate --config s5.toml --noise 0 --duration 60",
        "ofpid simulate --config s5.toml --set plant.coulomb=true --noise 0 --duration 60",
        "ofpid simulate --config s2.toml --noise 0 --duration 60",
    ] {
        let cells = row(&doc, &format!("`{sim}`"));
        let m = sim_metrics(&run_doc(sim, &dir, 0));
        assert_cell(cells[1], &[Some(m[0].0), Some(m[1].0)], sim);
        assert_cell(cells[2], &[m[0].1], sim);
        assert_cell(cells[3], &[m[0].2, m[1].2], sim);
    }

    // The trade-off table: the rows after the command's paragraph.
    let cmd = shown(&doc, "ofpid gains tradeoff --no-coulomb --substep 1e-4");
    let out = run_doc(cmd, &dir, 0);
    let table = &doc[doc.find(cmd).unwrap()..];
    let doc_rows: Vec<&str> = table
        .lines()
        .skip_while(|l| !l.starts_with("| K1"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .collect();
    let out_rows: Vec<&str> = out
        .lines()
        .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
        .collect();
    assert_eq!(doc_rows.len(), out_rows.len(), "{out}");
    for (d, o) in doc_rows.iter().zip(&out_rows) {
        let w: Vec<Option<f64>> = o.split_whitespace().map(|x| x.parse().ok()).collect();
        assert_eq!(o.split_whitespace().last(), Some("yes"), "{o}");
        let cells: Vec<&str> = d.trim_matches('|').split('|').map(str::trim).collect();
        let what = format!("tradeoff row {d}");
        for (c, a) in cells[..4].iter().zip(&w[..4]) {
            assert_cell(c, &[*a], &what);
        }
        assert_cell(cells[4], &[w[4], w[5]], &what);
        assert_cell(cells[5], &[w[6]], &what);
        assert_cell(cells[6], &[w[8], w[9]], &what);
    }

    // The certified --settle 5 set, and its margins on the fine grid.
    let toml = std::fs::read_to_string(dir.join("s5.toml")).unwrap();
    let block = doc
        .split("```toml\n[controller]\n")
        .nth(1)
        .and_then(|b| b.split("```").next())
        .unwrap();
    for line in block.lines() {
        assert!(toml.lines().any(|l| l == line), "{line} not in\n{toml}");
    }
    let check = run_doc(
        shown(&doc, "ofpid gains check --config s5.toml --grid fine"),
        &dir,
        0,
    );
    let side = |name: &str| -> (f64, f64) {
        let l = check
            .lines()
            .find(|l| l.starts_with(name) && l[name.len()..].starts_with(' '))
            .unwrap_or_else(|| panic!("{name} in {check}"));
        let n = numbers(&l[name.len()..]);
        (n[0], n[1])
    };
    let (l20, r20) = side("(20)");
    let (l21, r21) = side("(21)");
    let (l22, r22) = side("(22)");
    let (l23, _) = side("(23)");
    let (l24, r24) = side("(24)");
    let text = doc
        .split("its margins are: ")
        .nth(1)
        .and_then(|t| t.split("That is all five").next())
        .unwrap();
    let text = ["(20)", "(21)", "(22)", "(23)", "(24)"]
        .iter()
        .fold(text.to_string(), |t, c| t.replace(c, ""));
    let want = [l20, r20, l21, r21, l22, r22, l23, l24 - r24, l24, r24];
    assert_cell(&text, &want.map(Some), "fine-grid margins");

    // The Monte Carlo table.
    for cmd in [
        "ofpid gains montecarlo --no-coulomb --gains designed --settle 5 --seed 7 --horizon 150 --runs 200",
        "ofpid gains montecarlo --no-coulomb --gains paper --seed 7 --horizon 150 --runs 200",
        "ofpid gains montecarlo --no-coulomb --gains paper-kp150 --seed 7 --horizon 150 --runs 200",
    ] {
        let cells = row(&doc, &format!("`{cmd}`"));
        let out = run_doc(cmd, &dir, 0);
        let summary = out.lines().find(|l| l.starts_with("montecarlo:")).unwrap();
        let field = |k: &str| -> f64 {
            numbers(summary.split(k).nth(1).unwrap())[0]
        };
        assert_cell(cells[1], &[Some(field("converged=")), Some(field("runs="))], cmd);
        let slow = out
            .lines()
            .find(|l| l.starts_with("slowest converged:"))
            .unwrap();
        let n = numbers(slow.split(" at t = ").nth(1).unwrap());
        // t, q0 (2), q0' (2)
        assert_cell(cells[2], &n[..5].iter().map(|x| Some(*x)).collect::<Vec<_>>(), cmd);
        assert_cell(cells[3], &[Some(field("peak_torque="))], cmd);
    }
}

/// The first number after `prefix` in `text`.
fn after(text: &str, prefix: &str) -> String {
    let rest = text
        .split(prefix)
        .nth(1)
        .unwrap_or_else(|| panic!("{prefix:?} not in {text}"));
    tokens(rest).into_iter().next().unwrap()
}

#[test]
fn the_check_figures_of_docs_gains_md_are_what_gains_check_prints() {
    let dir = scratch_dir("gains-docs-check");
    let doc = std::fs::read_to_string(root().join("docs/gains.md")).unwrap();
    let finding = section(&doc, "## Finding for the paper's own example");
    let paper = run_doc(shown(finding, "ofpid gains check --preset paper"), &dir, 1);
    let kp150 = run_doc("ofpid gains check --preset paper-kp150", &dir, 1);
    assert!(finding.contains("`--preset paper-kp150`"));

    // the bounds paragraph: (document prefix, output prefix)
    for (d, o) in [
        ("`lambda_m(M) = ", "lambda_m(M) = "),
        ("`lambda_M(M) = ", "lambda_M(M) = "),
        ("closed\nform: ", "kg m^2 ["),
        ("`C_M = ", "C_M = "),
        ("`D = diag(", "D = diag("),
        ("`b = ", "b = "),
        ("`kappa = ", "kappa = "),
        ("`max s' = ", "max s' = "),
        ("`c0 = ", "lambda_M(M) max s' = "),
        ("`lambda < ", "allows lambda < "),
    ] {
        let shown = after(finding, d);
        let actual: f64 = after(&paper, o).parse().unwrap();
        assert!(
            shows(&shown, actual),
            "{d}: the document shows {shown}, check prints {actual}"
        );
    }

    // the table: each condition for both presets
    let check_row = |out: &str, name: &str| -> (f64, f64, bool, Vec<f64>) {
        let l = out
            .lines()
            .find(|l| l.starts_with(name) && l[name.len()..].starts_with("  "))
            .unwrap_or_else(|| panic!("{name} in {out}"));
        let n = numbers(&l[name.len()..]);
        let at = l
            .split("worst at dq = ")
            .nth(1)
            .map(numbers)
            .unwrap_or_default();
        (n[0], n[1], l.contains("holds"), at)
    };
    for (doc_name, name) in [
        ("(20)", "(20)"),
        ("(21)", "(21)"),
        ("(22) factor 4", "(22)"),
        ("(22) factor 2", "(22) factor 2"),
        ("(23) with 1/4", "(23)"),
        ("(23) with 1/2", "(23) with 1/2"),
        ("(24)", "(24)"),
    ] {
        let line = finding
            .lines()
            .find(|l| l.starts_with(&format!("| {doc_name} ")))
            .unwrap_or_else(|| panic!("no row {doc_name}"));
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        for (cell, out) in [(cells[1], &paper), (cells[2], &kp150)] {
            let (lhs, rhs, holds, at) = check_row(out, name);
            let what = format!("{doc_name} in {cell:?}");
            assert_eq!(cell.contains("holds"), holds, "{what}");
            assert_eq!(cell.contains("fails"), !holds, "{what}");
            let mut want = vec![Some(lhs)];
            if name.starts_with("(23)") || name.starts_with("(24)") {
                want.extend(at.iter().map(|x| Some(*x)));
            } else {
                want.push(Some(rhs));
            }
            let n = tokens(&cell.replace('*', "")).len().min(want.len());
            assert!(n > 0 || cell == "**fails**", "{what}: no figures");
            assert_cell(cell, &want[..n], &what);
        }
    }
}
