//! A [`monte_carlo`](crate::monte_carlo) study split over machines: shards, their runs as
//! JSON lines, and the merge of the parts back into the study a single run gives.
//!
//! * [`Shard`] `K/N` (0-based `K < N`) holds the runs `i` with `i mod N = K`. Run `i` draws its
//!   initial state from [`run_seed`]`(seed, i)` only, so the shards of a study together
//!   compute exactly the runs of one unsharded study, on any machines, in any order.
//! * [`write_part`] writes a part as JSON lines: a `study` record (the format, the joint count
//!   `N`, the shard, the [`MonteCarloSpec`] and the caller's description of what is studied,
//!   e.g. the gains and the robot), one `run` record per run ([`RunRecord`]), and an `end`
//!   record with the number of runs (its absence means the writer did not finish).
//! * [`part_joints`] reads the joint count of a part before its runs, so that a caller can
//!   pick the `N` to read it with; [`read_part`] reads one back (refusing a part of another
//!   joint count); [`merge`] checks that the parts are of one study and hold every run
//!   exactly once, and rebuilds the [`MonteCarlo`] result.
//! * [`plant_fingerprint`] identifies a robot by its dynamics, for a study description that
//!   must not depend on where the robot's file lies.
//!
//! Numbers are written so that they read back bit-equal: finite `f64` as JSON numbers
//! (shortest round-trip form), non-finite ones as the strings `"NaN"`, `"inf"`, `"-inf"`.

use crate::studies::{run_seed, ConvergenceRun, MonteCarlo, MonteCarloRun, MonteCarloSpec};
use ofpid_plant::{Plant, PlantState, Vector};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::io::{BufRead, Cursor, Read, Write};
use std::str::FromStr;

/// The `format` of the `study` record of the parts this version writes and reads (`/2`: the
/// record names the joint count).
pub const FORMAT: &str = "ofpid-gains-montecarlo/2";

/// Part `index` of `count` of a study: the runs `i` with `i mod count = index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shard {
    /// 0-based, `< count`.
    pub index: usize,
    /// Number of shards, `>= 1`.
    pub count: usize,
}

impl Shard {
    /// The whole study as one shard, `0/1`.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Shard `index` of `count`; `None` unless `count >= 1` and `index < count`.
    pub fn new(index: usize, count: usize) -> Option<Self> {
        (count >= 1 && index < count).then_some(Shard { index, count })
    }

    /// `true` if run `run` belongs to this shard.
    pub fn contains(&self, run: usize) -> bool {
        run % self.count == self.index
    }

    /// The run indices of this shard in a study of `runs` runs, ascending.
    pub fn indices(&self, runs: usize) -> Vec<usize> {
        (self.index..runs).step_by(self.count).collect()
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = String;

    /// `K/N` with `0 <= K < N`, e.g. `0/4` ... `3/4`.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "{s:?} is not a shard K/N: want whole numbers 0 <= K < N, e.g. 0/4 for the first of 4"
            )
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let k: usize = k.trim().parse().map_err(|_| bad())?;
        let n: usize = n.trim().parse().map_err(|_| bad())?;
        Shard::new(k, n).ok_or_else(bad)
    }
}

/// One run as a JSON line (`"record": "run"`). Units: rad, rad/s, s, N m.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunRecord {
    /// Position of the run in the study (0-based).
    pub index: usize,
    /// Its seed, [`run_seed`]`(spec.seed, index)`.
    pub seed: u64,
    /// Initial positions (rad).
    pub q0: Vec<f64>,
    /// Initial velocities (rad/s).
    pub dq0: Vec<f64>,
    /// `|q - q_d| < tol` on every joint from `settle` on, up to the end of the run.
    pub converged: bool,
    /// Settling time to `tol` (s); `null` if the run did not converge.
    pub settle: Option<f64>,
    /// Largest `|q_i - q_d,i|` at the end of the run (rad).
    #[serde(with = "lossless")]
    pub final_error: f64,
    /// Where the run ended (s): the horizon, or earlier at rest at the equilibrium.
    #[serde(with = "lossless")]
    pub stopped_at: f64,
    /// Largest commanded `|tau_i|` (N m).
    #[serde(with = "lossless")]
    pub peak_torque: f64,
}

impl RunRecord {
    /// The record of `run`.
    pub fn of<const N: usize>(run: &MonteCarloRun<N>) -> Self {
        let r = &run.result;
        RunRecord {
            index: run.index,
            seed: run.seed,
            q0: r.initial.q.iter().copied().collect(),
            dq0: r.initial.dq.iter().copied().collect(),
            converged: r.converged,
            settle: r.settle,
            final_error: r.final_error,
            stopped_at: r.stopped_at,
            peak_torque: r.peak_torque,
        }
    }

    /// The run back; `None` if `q0` or `dq0` does not have `N` entries.
    pub fn run<const N: usize>(&self) -> Option<MonteCarloRun<N>> {
        if self.q0.len() != N || self.dq0.len() != N {
            return None;
        }
        Some(MonteCarloRun {
            index: self.index,
            seed: self.seed,
            result: ConvergenceRun {
                initial: PlantState {
                    q: Vector::<N>::from_column_slice(&self.q0),
                    dq: Vector::<N>::from_column_slice(&self.dq0),
                },
                converged: self.converged,
                settle: self.settle,
                final_error: self.final_error,
                stopped_at: self.stopped_at,
                peak_torque: self.peak_torque,
            },
        })
    }
}

/// One line of a part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "record", rename_all = "snake_case")]
pub enum Record<S> {
    /// The first line: what the part is of.
    Study {
        /// [`FORMAT`].
        format: String,
        /// Joint count `N` of the robot: every run has `N` positions and velocities.
        joints: usize,
        /// Which runs the part holds.
        shard: Shard,
        /// The study's settings (the same in every part).
        spec: MonteCarloSpec,
        /// The caller's description of what is studied (the same in every part).
        study: S,
    },
    /// One run.
    Run(RunRecord),
    /// The last line: the number of run records written.
    End {
        /// Number of `run` lines.
        runs: usize,
    },
}

/// One part of a study, as read back by [`read_part`].
#[derive(Debug, Clone, PartialEq)]
pub struct Part<S, const N: usize> {
    /// Where it came from (a file name), for messages.
    pub name: String,
    /// The caller's description of what is studied.
    pub study: S,
    /// The study's settings.
    pub spec: MonteCarloSpec,
    /// Which runs the part holds.
    pub shard: Shard,
    /// Its runs, in file order.
    pub runs: Vec<MonteCarloRun<N>>,
}

/// Why a part cannot be read or the parts cannot be merged. Every message names the part.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// Reading failed.
    #[error("{part}: cannot read: {source}")]
    Io {
        /// The part's name.
        part: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A line is not a record of this format.
    #[error("{part}:{line}: not a Monte Carlo record: {message}")]
    Parse {
        /// The part's name.
        part: String,
        /// 1-based line number.
        line: usize,
        /// What serde_json says.
        message: String,
    },
    /// The first line is not the `study` record, or the format is another one.
    #[error("{part}: {what}")]
    Header {
        /// The part's name.
        part: String,
        /// What is wrong.
        what: String,
    },
    /// No `end` record: the writer did not finish (or the file was cut).
    #[error(
        "{part}: incomplete: no end record after {runs} runs (did the job that wrote it finish?)"
    )]
    Truncated {
        /// The part's name.
        part: String,
        /// Run records read.
        runs: usize,
    },
    /// A run does not fit the part: not in its shard, out of range, wrong seed or joint count.
    #[error("{part}:{line}: run {index}: {what}")]
    BadRun {
        /// The part's name.
        part: String,
        /// 1-based line number.
        line: usize,
        /// The run's index.
        index: usize,
        /// What is wrong.
        what: String,
    },
    /// The part is of a robot of another joint count.
    #[error("{part}: a study of {found} joints, not {expected} as the first part: parts of different robots do not merge")]
    Joints {
        /// The part's name.
        part: String,
        /// Its joint count.
        found: usize,
        /// The joint count asked for (that of the first part).
        expected: usize,
    },
    /// No parts were given.
    #[error("no parts to merge")]
    NoParts,
    /// Two parts are of different studies.
    #[error("{part} is not of the same study as {first}: its {what} differ")]
    Mixed {
        /// The first part's name.
        first: String,
        /// The other part's name.
        part: String,
        /// `"settings (spec)"` or `"gains, robot or setpoint (study)"`.
        what: &'static str,
    },
    /// A run is in two parts (or twice in one).
    #[error("run {index} is in {first} and again in {second}: a shard was given twice?")]
    Duplicate {
        /// The run's index.
        index: usize,
        /// Where it was first.
        first: String,
        /// Where it was again.
        second: String,
    },
    /// Runs are missing.
    #[error("{count} of {runs} runs are missing (indices {list}): a shard is missing?")]
    Missing {
        /// How many are missing.
        count: usize,
        /// Runs of the study.
        runs: usize,
        /// The first few missing indices.
        list: String,
    },
}

/// Writes a part: the `study` record, one `run` record per run, the `end` record; one JSON
/// object per line.
pub fn write_part<S: Serialize, W: Write, const N: usize>(
    mut out: W,
    study: &S,
    spec: &MonteCarloSpec,
    shard: Shard,
    runs: &[MonteCarloRun<N>],
) -> std::io::Result<()> {
    let mut line = |r: &Record<&S>| -> std::io::Result<()> {
        serde_json::to_writer(&mut out, r)?;
        out.write_all(b"\n")
    };
    line(&Record::Study {
        format: FORMAT.to_string(),
        joints: N,
        shard,
        spec: *spec,
        study,
    })?;
    for r in runs {
        line(&Record::Run(RunRecord::of(r)))?;
    }
    line(&Record::End { runs: runs.len() })?;
    out.flush()
}

/// Reads a part written by [`write_part`], checking each run against the part's shard and
/// spec (index in range and in the shard, seed = [`run_seed`]`(spec.seed, index)`, `N` joints)
/// and that the `end` record is there and counts the runs.
pub fn read_part<S: DeserializeOwned, R: BufRead, const N: usize>(
    name: &str,
    input: R,
) -> Result<Part<S, N>, MergeError> {
    let part = || name.to_string();
    let mut header: Option<(S, MonteCarloSpec, Shard)> = None;
    let mut runs = Vec::new();
    let mut end = None;
    for (i, text) in input.lines().enumerate() {
        let line = i + 1;
        let text = text.map_err(|source| MergeError::Io {
            part: part(),
            source,
        })?;
        if text.trim().is_empty() {
            continue;
        }
        if let Some(n) = end {
            return Err(MergeError::Header {
                part: part(),
                what: format!("line {line}: records after the end record (of {n} runs)"),
            });
        }
        if header.is_none() {
            // the format and the joint count first: a study record of another format or of
            // another N is refused by name, not as a record that does not parse
            if let Some(joints) = study_head(name, line, &text)? {
                if joints != N {
                    return Err(MergeError::Joints {
                        part: part(),
                        found: joints,
                        expected: N,
                    });
                }
            }
        }
        let rec: Record<S> = serde_json::from_str(&text).map_err(|e| MergeError::Parse {
            part: part(),
            line,
            message: e.to_string(),
        })?;
        match (rec, &header) {
            (
                Record::Study {
                    shard, spec, study, ..
                },
                None,
            ) => {
                if Shard::new(shard.index, shard.count).is_none() {
                    return Err(MergeError::Header {
                        part: part(),
                        what: format!("shard {shard} is not K/N with K < N"),
                    });
                }
                header = Some((study, spec, shard));
            }
            (Record::Study { .. }, Some(_)) => {
                return Err(MergeError::Header {
                    part: part(),
                    what: format!("line {line}: a second study record (parts concatenated? give them as separate files)"),
                })
            }
            (_, None) => {
                return Err(MergeError::Header {
                    part: part(),
                    what: "the first record is not the study record".to_string(),
                })
            }
            (Record::Run(r), Some((_, spec, shard))) => {
                let bad = |what: String| MergeError::BadRun {
                    part: part(),
                    line,
                    index: r.index,
                    what,
                };
                if r.index >= spec.runs {
                    return Err(bad(format!("out of range: the study has {} runs", spec.runs)));
                }
                if !shard.contains(r.index) {
                    return Err(bad(format!("not in shard {shard}")));
                }
                if r.seed != run_seed(spec.seed, r.index) {
                    return Err(bad(format!(
                        "seed {} is not that of run {} of seed {}",
                        r.seed, r.index, spec.seed
                    )));
                }
                let run = r
                    .run::<N>()
                    .ok_or_else(|| bad(format!("want {N} joints in q0 and dq0")))?;
                runs.push(run);
            }
            (Record::End { runs: n }, Some(_)) => {
                if n != runs.len() {
                    return Err(MergeError::Header {
                        part: part(),
                        what: format!(
                            "the end record counts {n} runs, the part holds {}",
                            runs.len()
                        ),
                    });
                }
                end = Some(n);
            }
        }
    }
    let Some((study, spec, shard)) = header else {
        return Err(MergeError::Header {
            part: part(),
            what: "empty: no study record".to_string(),
        });
    };
    if end.is_none() {
        return Err(MergeError::Truncated {
            part: part(),
            runs: runs.len(),
        });
    }
    Ok(Part {
        name: part(),
        study,
        spec,
        shard,
        runs,
    })
}

/// The first fields of a record: enough to tell a study record, its format and its `N`.
#[derive(Deserialize)]
struct Head {
    record: String,
    format: Option<String>,
    joints: Option<usize>,
}

/// The joint count of `text` (line `line` of part `name`) if it is a study record of
/// [`FORMAT`]; `None` if it is another record; an error if it is no record, a study record
/// of another format, or one without a joint count.
fn study_head(name: &str, line: usize, text: &str) -> Result<Option<usize>, MergeError> {
    let head: Head = serde_json::from_str(text).map_err(|e| MergeError::Parse {
        part: name.to_string(),
        line,
        message: e.to_string(),
    })?;
    if head.record != "study" {
        return Ok(None);
    }
    let format = head.format.unwrap_or_default();
    if format != FORMAT {
        return Err(MergeError::Header {
            part: name.to_string(),
            what: format!("format {format:?}, this ofpid reads {FORMAT:?}"),
        });
    }
    head.joints.map(Some).ok_or_else(|| MergeError::Header {
        part: name.to_string(),
        what: "the study record has no joint count".to_string(),
    })
}

/// A part whose first lines were read ahead ([`part_joints`]): those lines, then the rest.
pub type Replayed<R> = std::io::Chain<Cursor<Vec<u8>>, R>;

/// The joint count `N` of a part, from its study record (the first record), and the part
/// again, whole, to read with [`read_part`]`::<_, _, N>` (the lines read here come first).
pub fn part_joints<R: BufRead>(
    name: &str,
    mut input: R,
) -> Result<(usize, Replayed<R>), MergeError> {
    let mut seen = Vec::new();
    let mut line = 0;
    loop {
        let mut text = String::new();
        let n = input
            .read_line(&mut text)
            .map_err(|source| MergeError::Io {
                part: name.to_string(),
                source,
            })?;
        line += 1;
        seen.extend_from_slice(text.as_bytes());
        if n == 0 {
            return Err(MergeError::Header {
                part: name.to_string(),
                what: "empty: no study record".to_string(),
            });
        }
        if text.trim().is_empty() {
            continue;
        }
        return match study_head(name, line, text.trim_end())? {
            Some(joints) => Ok((joints, Cursor::new(seen).chain(input))),
            None => Err(MergeError::Header {
                part: name.to_string(),
                what: "the first record is not the study record".to_string(),
            }),
        };
    }
}

/// An identity of `plant` by its dynamics: a 64-bit FNV-1a hash (16 hex digits) of the bits
/// of `M(q)`, `C(q, dq) dq`, `G(q)`, `U(q)`, the viscous and the Coulomb friction at a few
/// fixed states. Two robots that simulate alike give the same value wherever their files
/// lie; a changed mass, link, damping or friction changes it.
pub fn plant_fingerprint<P: Plant<N>, const N: usize>(plant: &P) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: f64| {
        for b in x.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    eat(N as f64);
    plant.viscous_friction().iter().for_each(|&x| eat(x));
    let c = plant.coulomb_friction();
    c.positive
        .iter()
        .chain(c.negative.iter())
        .for_each(|&x| eat(x));
    for i in 0..4 {
        let x = crate::studies::run_initial_state::<N>(run_seed(0x0f91d, i), 2.0);
        plant.mass_matrix(&x.q).iter().for_each(|&v| eat(v));
        plant
            .coriolis_torque(&x.q, &x.dq)
            .iter()
            .for_each(|&v| eat(v));
        plant.gravity(&x.q).iter().for_each(|&v| eat(v));
        eat(plant.potential_energy(&x.q));
    }
    format!("{h:016x}")
}

/// Merges parts of one study into its result: every part must have the same spec and study
/// description, and together they must hold every run `0..spec.runs` exactly once. The
/// result equals what [`crate::monte_carlo`] returns for the whole study.
pub fn merge<S: PartialEq, const N: usize>(
    parts: Vec<Part<S, N>>,
) -> Result<(S, MonteCarlo<N>), MergeError> {
    let mut parts = parts.into_iter();
    let first = parts.next().ok_or(MergeError::NoParts)?;
    let spec = first.spec;
    let mut slots: Vec<Option<(MonteCarloRun<N>, usize)>> = vec![None; spec.runs];
    let mut names = vec![first.name.clone()];
    let mut put = |run: MonteCarloRun<N>, from: usize, names: &[String]| {
        let slot = &mut slots[run.index];
        if let Some((_, was)) = slot {
            return Err(MergeError::Duplicate {
                index: run.index,
                first: names[*was].clone(),
                second: names[from].clone(),
            });
        }
        *slot = Some((run, from));
        Ok(())
    };
    for run in first.runs {
        put(run, 0, &names)?;
    }
    for p in parts {
        let what = if p.spec != spec {
            Some("settings (spec)")
        } else if p.study != first.study {
            Some("gains, robot or setpoint (study)")
        } else {
            None
        };
        if let Some(what) = what {
            return Err(MergeError::Mixed {
                first: first.name,
                part: p.name,
                what,
            });
        }
        names.push(p.name);
        let from = names.len() - 1;
        for run in p.runs {
            put(run, from, &names)?;
        }
    }
    let missing: Vec<usize> = (0..spec.runs).filter(|&i| slots[i].is_none()).collect();
    if !missing.is_empty() {
        let mut list: Vec<String> = missing.iter().take(8).map(|i| i.to_string()).collect();
        if missing.len() > 8 {
            list.push("...".to_string());
        }
        return Err(MergeError::Missing {
            count: missing.len(),
            runs: spec.runs,
            list: list.join(", "),
        });
    }
    let runs = slots.into_iter().flatten().map(|(r, _)| r).collect();
    Ok((first.study, MonteCarlo::from_runs(spec, runs)))
}

/// `f64` as a JSON number if finite, else `"NaN"`, `"inf"` or `"-inf"` (serde_json would
/// write `null`, losing which).
mod lossless {
    use serde::{de, Deserializer, Serializer};
    use std::fmt;

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            s.serialize_f64(*x)
        } else if x.is_nan() {
            s.serialize_str("NaN")
        } else if *x > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }

    struct V;
    impl de::Visitor<'_> for V {
        type Value = f64;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a number or \"NaN\", \"inf\", \"-inf\"")
        }
        fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
            Ok(v)
        }
        fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
            Ok(v as f64)
        }
        fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
            Ok(v as f64)
        }
        fn visit_str<E: de::Error>(self, v: &str) -> Result<f64, E> {
            match v {
                "NaN" => Ok(f64::NAN),
                "inf" => Ok(f64::INFINITY),
                "-inf" => Ok(f64::NEG_INFINITY),
                _ => Err(E::invalid_value(de::Unexpected::Str(v), &self)),
            }
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        d.deserialize_any(V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bounds::paper_arm_without_coulomb;
    use crate::studies::{monte_carlo, monte_carlo_runs};
    use ofpid_core::RegulatorConfig;

    fn spec() -> MonteCarloSpec {
        MonteCarloSpec {
            runs: 10,
            seed: 7,
            horizon: 3.0,
            ..MonteCarloSpec::default()
        }
    }

    /// The parts of `spec` on the paper's gains, written and read back.
    fn parts(spec: &MonteCarloSpec, count: usize, study: &str) -> Vec<Part<String, 2>> {
        let arm = paper_arm_without_coulomb();
        let cfg = RegulatorConfig::paper();
        (0..count)
            .map(|k| {
                let shard = Shard::new(k, count).unwrap();
                let runs =
                    monte_carlo_runs(&cfg, &arm, spec, shard.indices(spec.runs), &|| ()).unwrap();
                let mut buf = Vec::new();
                write_part(&mut buf, &study.to_string(), spec, shard, &runs).unwrap();
                read_part(&format!("part{k}.jsonl"), buf.as_slice()).unwrap()
            })
            .collect()
    }

    #[test]
    fn shards_parse_and_partition_the_runs() {
        assert_eq!("2/4".parse::<Shard>(), Ok(Shard { index: 2, count: 4 }));
        for bad in ["4/4", "-1/4", "1/0", "1", "a/b", "1/4/2"] {
            let e = bad.parse::<Shard>().unwrap_err();
            assert!(e.contains("0 <= K < N"), "{bad}: {e}");
        }
        let mut all: Vec<usize> = (0..3)
            .flat_map(|k| Shard::new(k, 3).unwrap().indices(10))
            .collect();
        all.sort_unstable();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
        assert_eq!(Shard::new(1, 3).unwrap().indices(10), vec![1, 4, 7]);
    }

    #[test]
    fn four_shards_merged_equal_one_run_and_non_finite_numbers_survive() {
        let spec = spec();
        let whole = monte_carlo(
            &RegulatorConfig::paper(),
            &paper_arm_without_coulomb(),
            &spec,
            &|| (),
        )
        .unwrap();
        let mut p = parts(&spec, 4, "paper");
        p.reverse(); // order of the parts does not matter
        let (study, merged) = merge(p).unwrap();
        assert_eq!(study, "paper");
        assert_eq!(merged, whole);
        // bit-equal numbers, and NaN / inf survive the round trip
        let mut run = whole.runs[3];
        run.result.final_error = f64::NAN;
        run.result.peak_torque = f64::INFINITY;
        run.result.stopped_at = 0.1 + 0.2;
        let rec = RunRecord::of(&run);
        let text = serde_json::to_string(&Record::<()>::Run(rec)).unwrap();
        assert!(text.contains("\"final_error\":\"NaN\""), "{text}");
        let Record::Run(back) = serde_json::from_str::<Record<()>>(&text).unwrap() else {
            panic!("{text}")
        };
        let back = back.run::<2>().unwrap();
        assert!(back.result.final_error.is_nan());
        assert_eq!(back.result.peak_torque, f64::INFINITY);
        assert_eq!(back.result.stopped_at.to_bits(), (0.1f64 + 0.2).to_bits());
        assert_eq!(back.result.initial, run.result.initial);
    }

    #[test]
    fn merge_refuses_missing_duplicated_and_mixed_parts() {
        let spec = spec();
        let p = parts(&spec, 3, "paper");
        // a shard missing
        let e = merge(vec![p[0].clone(), p[2].clone()]).unwrap_err();
        assert!(
            matches!(
                e,
                MergeError::Missing {
                    count: 3,
                    runs: 10,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("indices 1, 4, 7"), "{e}");
        // a shard twice
        let e = merge(vec![p[0].clone(), p[1].clone(), p[1].clone(), p[2].clone()]).unwrap_err();
        assert!(matches!(e, MergeError::Duplicate { index: 1, .. }), "{e}");
        // another spec (seed), another study description
        let other = MonteCarloSpec { seed: 8, ..spec };
        let q = parts(&other, 3, "paper");
        let e = merge(vec![p[0].clone(), q[1].clone(), p[2].clone()]).unwrap_err();
        assert!(
            matches!(
                e,
                MergeError::Mixed {
                    what: "settings (spec)",
                    ..
                }
            ),
            "{e}"
        );
        let r = parts(&spec, 3, "designed");
        let e = merge(vec![p[0].clone(), r[1].clone(), p[2].clone()]).unwrap_err();
        assert!(matches!(e, MergeError::Mixed { .. }), "{e}");
        assert!(merge::<String, 2>(vec![]).is_err());
    }

    #[test]
    fn read_part_refuses_cut_or_foreign_files() {
        let spec = spec();
        let arm = paper_arm_without_coulomb();
        let cfg = RegulatorConfig::paper();
        let shard = Shard::new(1, 2).unwrap();
        let runs = monte_carlo_runs(&cfg, &arm, &spec, shard.indices(10), &|| ()).unwrap();
        let mut buf = Vec::new();
        write_part(&mut buf, &"x".to_string(), &spec, shard, &runs).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 7);
        let read = |t: &str| read_part::<String, _, 2>("p", t.as_bytes());
        assert!(read(&text).is_ok());
        // cut before the end record
        let cut = lines[..5].join("\n");
        assert!(matches!(
            read(&cut),
            Err(MergeError::Truncated { runs: 4, .. })
        ));
        // a run of another shard
        let moved = text.replace(
            "\"record\":\"run\",\"index\":1,",
            "\"record\":\"run\",\"index\":2,",
        );
        let e = read(&moved).unwrap_err();
        assert!(e.to_string().contains("not in shard 1/2"), "{e}");
        // not JSON, no header
        assert!(matches!(
            read("hello"),
            Err(MergeError::Parse { line: 1, .. })
        ));
        assert!(matches!(read(lines[1]), Err(MergeError::Header { .. })));
        assert!(matches!(read(""), Err(MergeError::Header { .. })));
    }

    #[test]
    fn three_joint_parts_carry_their_joint_count_and_merge_only_with_their_own() {
        use crate::studies::tests::{three_joint_gains, three_joint_plant};
        let plant = three_joint_plant();
        let cfg = three_joint_gains();
        let spec = MonteCarloSpec {
            runs: 5,
            seed: 2,
            max_speed: 2.0,
            horizon: 0.5,
            ..MonteCarloSpec::default()
        };
        let whole = monte_carlo(&cfg, &plant, &spec, &|| ()).unwrap();
        let texts: Vec<Vec<u8>> = (0..2)
            .map(|k| {
                let shard = Shard::new(k, 2).unwrap();
                let runs = monte_carlo_runs(&cfg, &plant, &spec, shard.indices(5), &|| ()).unwrap();
                let mut buf = Vec::new();
                write_part(&mut buf, &"three".to_string(), &spec, shard, &runs).unwrap();
                buf
            })
            .collect();
        let first = String::from_utf8(texts[0].clone()).unwrap();
        assert!(first.starts_with(&format!(
            "{{\"record\":\"study\",\"format\":\"{FORMAT}\",\"joints\":3,"
        )));
        // the joint count is read first; the part then reads whole, blank lines included
        let padded = [b"\n".as_slice(), &texts[0]].concat();
        let (n, again) = part_joints("p0", padded.as_slice()).unwrap();
        assert_eq!(n, 3);
        let p0 = read_part::<String, _, 3>("p0", again).unwrap();
        let p1 = read_part::<String, _, 3>("p1", texts[1].as_slice()).unwrap();
        let (_, merged) = merge(vec![p1, p0.clone()]).unwrap();
        assert_eq!(merged, whole);
        // read as another joint count: refused by name, not as a record that does not parse
        let e = read_part::<String, _, 2>("p1", texts[1].as_slice()).unwrap_err();
        assert!(
            matches!(
                e,
                MergeError::Joints {
                    found: 3,
                    expected: 2,
                    ..
                }
            ),
            "{e}"
        );
        assert!(
            e.to_string().contains("p1: a study of 3 joints, not 2"),
            "{e}"
        );
        // a part of the previous format is named as such
        let old = first.replacen(FORMAT, "ofpid-gains-montecarlo/1", 1);
        let e = part_joints("old", old.as_bytes()).unwrap_err();
        assert!(e.to_string().contains("this ofpid reads"), "{e}");
        assert!(part_joints("e", "\n\n".as_bytes()).is_err());
    }

    #[test]
    fn the_fingerprint_tells_robots_apart_and_not_copies() {
        use crate::studies::tests::three_joint_plant;
        let a = three_joint_plant();
        assert_eq!(plant_fingerprint(&a), plant_fingerprint(&a.clone()));
        assert_eq!(plant_fingerprint(&a).len(), 16);
        let damped = a
            .clone()
            .with_damping(Vector::<3>::new(2.0, 1.75, 9.0))
            .unwrap();
        assert_ne!(plant_fingerprint(&a), plant_fingerprint(&damped));
        let arm = paper_arm_without_coulomb();
        let with = ofpid_plant::TwoLinkArm::paper();
        assert_ne!(plant_fingerprint(&arm), plant_fingerprint(&with));
    }
}
