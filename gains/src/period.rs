//! Gains for the `T` they will run at: the designer of [`crate::design()`] (the paper's
//! continuous-time conditions) inside a bounded search that also asks the loop as it runs.
//!
//! A candidate is accepted only if
//! 1. the sampled-data loop at the configured `T`, with the bus's delay, is locally stable at
//!    `q_d` and (frozen) along the move, with room: the largest stable period is at least
//!    [`Deployment::period_margin`] times `T` ([`crate::sampled`]);
//! 2. the holding torque `G(q_d)` fits the torque limits;
//! 3. the nonlinear loop, simulated on the configured move at `T` with the torque limits on,
//!    does not diverge and never needs more than the limit (no clamped sample);
//! 4. with a settling-time target, that simulation settles within it.
//!
//! The candidates are the wished design first, then softer ones: the stiffness scaled down
//! and the damping ratio lowered (a large `Kd` anywhere raises the `Kp` that (24) demands of
//! every joint, through `lambda_M(Kd)`, and a light joint then cannot take it at `T`). At most
//! [`MAX_CANDIDATES`] designs are tried. When none passes, the error says which requirement
//! failed and carries the best candidate found.

use crate::design::{Design, DesignError, KpOrder, Wishes};
use crate::sampled::{LargestPeriod, SampledAnalysis, SampledError, SimulatedRun};
use ofpid_core::RegulatorConfig;
use ofpid_plant::Vector;

/// How the gains will run: what [`design_for_period`] checks besides (20)-(24).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deployment<const N: usize> {
    /// The torque limits the loop runs with (N m); written into the designed configuration.
    pub torque_limit: Option<Vector<N>>,
    /// The largest stable period must be at least this many times `T` (`>= 1`).
    pub period_margin: f64,
    /// A settling-time target to 0.01 rad for the simulated move (s).
    pub settle: Option<f64>,
}

/// The candidates, in order: (stiffness scale, damping-ratio factor, Kp order). The wished
/// design first, then the wrists' `Kp` lowered first, then a smaller `Kd` everywhere (it sets
/// the `Kp` that (24) asks of every joint), then a softer stiffness.
const CANDIDATES: [(f64, f64, KpOrder); 14] = [
    (1.0, 1.0, KpOrder::JointOrder),
    (1.0, 1.0, KpOrder::LightestFirst),
    (1.0, 0.6, KpOrder::LightestFirst),
    (1.0, 0.35, KpOrder::LightestFirst),
    (1.0, 0.2, KpOrder::LightestFirst),
    (1.0, 0.1, KpOrder::LightestFirst),
    (0.5, 1.0, KpOrder::LightestFirst),
    (0.5, 0.35, KpOrder::LightestFirst),
    (0.5, 0.1, KpOrder::LightestFirst),
    (0.25, 0.6, KpOrder::LightestFirst),
    (0.25, 0.2, KpOrder::LightestFirst),
    (0.1, 0.35, KpOrder::LightestFirst),
    (0.1, 0.1, KpOrder::LightestFirst),
    (0.05, 0.1, KpOrder::LightestFirst),
];
/// Designs tried at most.
pub const MAX_CANDIDATES: usize = CANDIDATES.len();

/// What a candidate missed, in the order they are checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Missed {
    /// `G(q_d)` exceeds the torque limits: no gains hold `q_d`.
    Holding,
    /// The sampled-data loop is unstable at `T` (or has less than the period margin).
    Period,
    /// The simulated move diverges.
    Diverges,
    /// The simulated move needs more than the torque limit.
    TorqueLimit,
    /// The simulated move settles later than the target.
    Settle,
}

impl Missed {
    /// In words, for messages.
    pub fn words(&self) -> &'static str {
        match self {
            Missed::Period => "stability at the sample period T (with the period margin)",
            Missed::Holding => "the torque limit at q_d (G(q_d) does not fit)",
            Missed::Diverges => "a bounded simulated move",
            Missed::TorqueLimit => "the torque limit on the configured move",
            Missed::Settle => "the settling-time target",
        }
    }
}

/// One candidate's design and what the loop as it runs says of it.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate<const N: usize> {
    /// The design (the configuration carries the deployment's torque limits).
    pub design: Design<N>,
    /// Its sampled-data analysis at `T`.
    pub analysis: SampledAnalysis<N>,
    /// Its simulated move (absent if the analysis already failed).
    pub run: Option<SimulatedRun<N>>,
    /// The first requirement it misses, `None` when accepted.
    pub missed: Option<Missed>,
    /// Stiffness scale and damping-ratio factor of this candidate.
    pub softening: (f64, f64),
}

/// The result of [`design_for_period`]: the accepted candidate and how many were tried.
#[derive(Debug, Clone, PartialEq)]
pub struct PeriodDesign<const N: usize> {
    /// The accepted candidate.
    pub chosen: Candidate<N>,
    /// Candidates designed.
    pub tried: usize,
}

/// Why no gains were returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PeriodDesignError<const N: usize> {
    /// The continuous-time designer refused (e.g. an undamped joint).
    #[error(transparent)]
    Design(#[from] DesignError),
    /// The sampled-data model could not be evaluated.
    #[error(transparent)]
    Sampled(#[from] SampledError),
    /// No candidate met every requirement; `best` came closest (it misses `missed`).
    #[error("no gains found that meet {}: {tried} candidate designs tried", .missed.words())]
    Missed {
        /// What the best candidate misses.
        missed: Missed,
        /// The candidate that came closest.
        best: Box<Option<Candidate<N>>>,
        /// Candidates designed.
        tried: usize,
    },
}

/// Designs gains for `wishes` that meet the continuous-time conditions on the evidence at
/// hand (as [`crate::design()`]) and the requirements of the module documentation at the
/// wishes' `T`. `design` designs one candidate from softened wishes; `analyse` gives the
/// sampled-data analysis of a configuration; `simulate` runs the configured move with it.
/// `progress(i, total)` is called before each candidate.
pub fn design_for_period<const N: usize>(
    wishes: &Wishes<N>,
    deployment: &Deployment<N>,
    design: &mut dyn FnMut(&Wishes<N>) -> Result<Design<N>, DesignError>,
    analyse: &mut dyn FnMut(&RegulatorConfig<N>) -> Result<SampledAnalysis<N>, SampledError>,
    simulate: &mut dyn FnMut(&RegulatorConfig<N>) -> SimulatedRun<N>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<PeriodDesign<N>, PeriodDesignError<N>> {
    let margin = deployment.period_margin.max(1.0);
    let t = wishes.sample_period;
    let mut best: Option<Candidate<N>> = None;
    let mut tried = 0;
    let mut first_error: Option<DesignError> = None;
    // the stiffness the unsoftened design arrives at, scaled for the softer candidates
    let mut base_stiffness: Option<Vector<N>> = wishes.stiffness;
    for &(ks, zf, order) in &CANDIDATES {
        progress(tried, MAX_CANDIDATES);
        let mut w = *wishes;
        w.damping_ratio = wishes.damping_ratio * zf;
        w.kp_order = order;
        if ks < 1.0 {
            if wishes.settle.is_some() {
                // a softer stiffness would miss the settling target
                continue;
            }
            match base_stiffness {
                Some(k) => {
                    w.stiffness = Some(k * ks);
                    w.settle = None;
                }
                None => continue,
            }
        }
        tried += 1;
        let mut d = match design(&w) {
            Ok(d) => d,
            Err(e) => {
                first_error.get_or_insert(e);
                continue;
            }
        };
        if base_stiffness.is_none() {
            base_stiffness = Some(d.config.kp + d.config.ki);
        }
        d.config.torque_limit = deployment.torque_limit;
        let analysis = analyse(&d.config)?;
        let period_ok = analysis.stable()
            && match analysis.largest_period() {
                LargestPeriod::None => false,
                LargestPeriod::Bounded(x) => x >= margin * t,
                LargestPeriod::AtLeast(_) => true,
            };
        let mut c = Candidate {
            design: d,
            analysis,
            run: None,
            missed: None,
            softening: (ks, zf),
        };
        c.missed = if !c.analysis.holds_within_limit() {
            Some(Missed::Holding)
        } else if !period_ok {
            Some(Missed::Period)
        } else {
            let run = simulate(&c.design.config);
            let m = if run.diverged() {
                Some(Missed::Diverges)
            } else if run.clamped_samples > 0 {
                Some(Missed::TorqueLimit)
            } else {
                match (deployment.settle, &run.outcome) {
                    (Some(target), crate::sampled::RunOutcome::Settled { at }) if *at <= target => {
                        None
                    }
                    (Some(_), _) => Some(Missed::Settle),
                    (None, _) => None,
                }
            };
            c.run = Some(run);
            m
        };
        if c.missed.is_none() {
            return Ok(PeriodDesign { chosen: c, tried });
        }
        // closer = a later requirement missed; ties keep the earlier (stiffer) candidate
        let closer = match &best {
            None => true,
            Some(b) => c.missed > b.missed,
        };
        if closer {
            best = Some(c);
        }
    }
    match best {
        None => {
            Err(first_error
                .map(PeriodDesignError::Design)
                .unwrap_or(PeriodDesignError::Missed {
                    missed: Missed::Period,
                    best: Box::new(None),
                    tried,
                }))
        }
        Some(b) => Err(PeriodDesignError::Missed {
            missed: b.missed.expect("a rejected candidate"),
            best: Box::new(Some(b)),
            tried,
        }),
    }
}
