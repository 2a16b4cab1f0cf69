//! The loop as it runs, for `ofpid gains check`, `design` and `sampled`: the sampled-data
//! analysis at the configured `T` (local) and nonlinear simulations at `T` with the torque
//! limits on. The computing is in `ofpid_gains::sampled`; this module wires it to the
//! resolved [`Setup`] (its bus delay, torque limits, move and start) and prints it.

use anyhow::Context;
use ofpid_core::{Discretisation, RegulatorConfig, Vector};
use ofpid_gains::sampled::{
    self, random_starts, simulated_run, LargestPeriod, RunOutcome, SampledAnalysis, SimulatedRun,
    Where, DIVERGENCE_BOUND,
};
use ofpid_setup::Setup;
use std::fmt::Write as _;

/// The torque limit the loop runs with: the tighter of the regulator's and the actuator's
/// (the bus's drives) per joint (N m).
pub fn torque_limit<const N: usize>(
    setup: &Setup<N>,
    cfg: &RegulatorConfig<N>,
) -> Option<Vector<N>> {
    sampled::tighter_limit(cfg.torque_limit, setup.actuator().torque_limit)
}

/// The sampled-data analysis of `cfg` on the setup's robot at its `T`, bus delay, start and
/// torque limits.
pub fn analysis<const N: usize>(
    setup: &Setup<N>,
    cfg: &RegulatorConfig<N>,
) -> anyhow::Result<SampledAnalysis<N>> {
    sampled::analyse(
        setup.plant(),
        cfg,
        &setup.simulation().initial_q,
        setup.actuator().delay_samples,
        torque_limit(setup, cfg),
    )
    .context("sampled-data analysis")
}

fn list(v: &[f64], prec: usize) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:.prec$}")).collect();
    items.join(", ")
}

/// A period in s, with enough digits to compare with `T`.
pub fn period(p: &LargestPeriod) -> String {
    match *p {
        LargestPeriod::None => "none (unstable even as T -> 0)".to_string(),
        LargestPeriod::Bounded(t) => format!("{t:.4e} s"),
        LargestPeriod::AtLeast(t) => format!(">= {t:.4e} s (stable on the whole scan)"),
    }
}

/// The analysis as text: one row per configuration, then the verdict line.
pub fn fmt_analysis<const N: usize>(a: &SampledAnalysis<N>) -> String {
    let mut s = String::new();
    let disc = match a.discretisation {
        Discretisation::ForwardEuler => "forward-Euler",
        Discretisation::ZeroOrderHold => "zero-order-hold",
    };
    let delay = match a.delay_samples {
        0 => "torque applied at the sample".to_string(),
        1 => "torque applied 1 sample later (the bus)".to_string(),
        d => format!("torque applied {d} samples later (the bus)"),
    };
    let _ = writeln!(
        s,
        "sampled-data loop at T = {} s (LOCAL: linearised; {disc} filter and integral, torque held over each period, {delay}):",
        a.sample_period
    );
    let _ = writeln!(
        s,
        "  {:<14} {:>12} {:>11} {:>13} {:>14} {:>24}   q rad",
        "where", "radius", "margin", "slowest mode", "continuous Re", "largest stable T"
    );
    for p in &a.points {
        let at = match p.at {
            Where::Setpoint => "q_d".to_string(),
            Where::Move(f) => format!("move {:>3.0} %", 100.0 * f),
        };
        let slow = if p.slowest_time_constant.is_finite() {
            format!("{:.4} s", p.slowest_time_constant)
        } else {
            "unstable".to_string()
        };
        let _ = writeln!(
            s,
            "  {:<14} {:>12.8} {:>11.3e} {:>13} {:>12.4} /s {:>24}   [{}]{}",
            at,
            p.radius,
            p.margin,
            slow,
            p.continuous_abscissa,
            period(&p.largest_period),
            list(p.linearisation.q.as_slice(), 3),
            if p.stable() { "" } else { "  UNSTABLE" }
        );
    }
    let _ = writeln!(
        s,
        "  holding torque G(q_d) = [{}] N m{}",
        list(a.holding_torque.as_slice(), 3),
        match &a.torque_limit {
            None => String::new(),
            Some(l) if a.holds_within_limit() => {
                format!(", within the torque limits [{}]", list(l.as_slice(), 1))
            }
            Some(l) => format!(
                ", BEYOND the torque limits [{}]: q_d cannot be held",
                list(l.as_slice(), 1)
            ),
        }
    );
    let largest = a.largest_period();
    let _ = writeln!(
        s,
        "  stable at T = {} s: {} (largest stable T over these configurations: {})",
        a.sample_period,
        if a.stable() {
            "YES, locally (at q_d; frozen along the move)"
        } else {
            "NO"
        },
        period(&largest)
    );
    s
}

/// The configured start and `starts` seeded random ones, each run for the configured
/// duration at `T` with the setup's sensor (noise-free), actuator, torque limits and move.
pub fn runs<const N: usize>(
    setup: &Setup<N>,
    cfg: &RegulatorConfig<N>,
    starts: usize,
    seed: u64,
) -> anyhow::Result<Vec<SimulatedRun<N>>> {
    runs_for(setup, cfg, starts, seed, setup.simulation().duration)
}

/// [`runs`] for `duration` (s) each instead of the configured duration. The caller checks the
/// work against `ofpid_gains::limits` before (check and design do, before anything else).
pub fn runs_for<const N: usize>(
    setup: &Setup<N>,
    cfg: &RegulatorConfig<N>,
    starts: usize,
    seed: u64,
    duration: f64,
) -> anyhow::Result<Vec<SimulatedRun<N>>> {
    let mut limits = [None; N];
    if let Some(u) = setup.plant().urdf() {
        for (l, j) in limits.iter_mut().zip(u.limits()) {
            if j.lower.is_finite() && j.upper.is_finite() && j.lower < j.upper {
                *l = Some((j.lower, j.upper));
            }
        }
    }
    if let Ok(can) = setup.can("the drives' position limits") {
        for (l, j) in limits.iter_mut().zip(&can.joints) {
            if let Some(p) = j.position_limits {
                *l = Some(p);
            }
        }
    }
    let mut from = vec![setup.simulation().initial_q];
    from.extend(random_starts::<N>(starts, seed, &limits));
    let samples = setup.samples(Some(duration)) as usize;
    let limit = torque_limit(setup, cfg);
    let mut out = Vec::with_capacity(from.len());
    for q0 in from {
        let mut cl = setup.closed_loop(0.0).context("simulation")?;
        cl.regulator_mut()
            .set_config(*cfg)
            .map_err(|e| anyhow::anyhow!("[controller] {e}"))?;
        cl.robot_mut()
            .set_state(ofpid_plant::PlantState::at_rest(q0))
            .context("simulation")?;
        out.push(simulated_run(cl, samples, 0.01, DIVERGENCE_BOUND, limit));
    }
    Ok(out)
}

/// One run in words.
fn run_words<const N: usize>(r: &SimulatedRun<N>) -> String {
    let what = match &r.outcome {
        RunOutcome::Settled { at } => format!("settles to 0.01 rad in {at:.3} s"),
        RunOutcome::Unsettled { final_error } => {
            format!("bounded, not within 0.01 rad at the end ({final_error:.4} rad)")
        }
        RunOutcome::Diverged { at, joint, error } => {
            format!(
                "DIVERGES: joint {} is {error:.3e} rad off at t = {at:.3} s",
                joint + 1
            )
        }
        RunOutcome::Failed { reason } => format!("FAILS: {reason}"),
    };
    let clamp = if r.clamped_samples > 0 {
        format!(
            ", clamped at the torque limit in {} samples",
            r.clamped_samples
        )
    } else {
        String::new()
    };
    format!(
        "{what}; peak |tau| [{}] N m{clamp}",
        list(r.peak_torque.as_slice(), 1)
    )
}

/// The runs as text; the first is the configured start.
pub fn fmt_runs<const N: usize>(runs: &[SimulatedRun<N>], duration: f64, seed: u64) -> String {
    let mut s = String::new();
    let each = if duration.is_finite() {
        format!("{duration} s each, ")
    } else {
        String::new()
    };
    let _ = writeln!(
        s,
        "nonlinear loop simulated at T with the torque limits on ({each}no noise; evidence, not a proof):"
    );
    for (i, r) in runs.iter().enumerate() {
        let from = if i == 0 {
            "configured start".to_string()
        } else {
            format!("random start {i} (seed {seed})")
        };
        let _ = writeln!(
            s,
            "  {from:<26} q0 = [{}] rad: {}",
            list(r.start.as_slice(), 3),
            run_words(r)
        );
    }
    let bad = runs.iter().filter(|r| r.diverged()).count();
    let _ = writeln!(s, "  {} of {} runs diverge", bad, runs.len());
    s
}
