//! Sampled-data stability of the loop as it runs: the regulator as implemented at the sample
//! period `T`, its torque held over each period (zero-order hold), and the robot linearised.
//!
//! The paper's conditions (20)-(24) are for the continuous-time loop. The loop that runs
//! measures `q` at `kT`, computes the torque with the discretised filter and integral of
//! `ofpid-core` ([`Discretisation`]), and holds that torque until the next sample (after
//! `delay` whole samples on a bus). Near the equilibrium `q = q_d` this is a linear discrete
//! system, and its spectral radius decides local stability:
//!
//! ```text
//! plant   M e'' + D e' + K_g e = u                     (e = q - q_d, K_g = dG/dq at q)
//!         exact zero-order-hold discretisation over T: x+ = Ad x + Bd u(k - delay)
//! filter  w+ = phi w - gamma e      (phi = 1 - aT or exp(-aT), gamma = (1 - phi) b)
//! integral j+ = j + T lambda s'(0) e                   (s is linear for |e| < delta)
//! torque  u = -(Kp + Ki) e - Ki j - Kd (w + B e)
//! ```
//!
//! `w` and `j` are the filter state and the integral less their equilibrium values, so the
//! torque deviation `u` is about the holding torque `G(q_d)`. Coulomb friction (not smooth)
//! and the torque clamp (inactive near the equilibrium, if `|G(q_d)|` fits the limit) are not
//! in the linearisation. This is a *local* result: it says whether small errors decay at
//! this `T`, not that every start converges. Away from `q_d` (the configurations the move
//! passes) the same model is *frozen* at that `q`: a heuristic for where the robot's inertia
//! or gravity gradient is largest, not a proof. The nonlinear loop is checked by simulation
//! ([`SimulatedCheck`]).
//!
//! The largest stable period is found by a geometric scan of `T' = T r^k` from `T/1000` up,
//! then bisection at the first crossing: it is the end of the interval of stable periods
//! that contains the small ones, as far as the scan resolves it.
//!
//! Units: rad, rad/s, N m, s; `K_g` in N m/rad.

use nalgebra::{Complex, DMatrix};
use ofpid_core::{Discretisation, RegulatorConfig};
use ofpid_plant::{Matrix, Plant, Vector};
use serde::Serialize;

/// The robot linearised at one configuration `q`: `M(q) e'' + D e' + K_g(q) e = u`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Linearisation<const N: usize> {
    /// Where the robot is linearised (rad).
    pub q: Vector<N>,
    /// Inertia matrix `M(q)` (kg m^2).
    pub mass: Matrix<N>,
    /// Gravity gradient `K_g = dG/dq` at `q` (N m/rad), symmetric (the Hessian of `U`).
    pub gravity_gradient: Matrix<N>,
    /// Viscous friction `D` (N m s/rad).
    pub damping: Vector<N>,
    /// Gravity torque `G(q)` (N m): the holding torque at an equilibrium.
    pub gravity: Vector<N>,
}

impl<const N: usize> Linearisation<N> {
    /// `M`, `D` and `G` from the plant at `q`; `K_g` by central differences of `G`
    /// ([`crate::bounds::gravity_jacobian`]), symmetrised.
    pub fn of<P: Plant<N> + ?Sized>(plant: &P, q: &Vector<N>) -> Self {
        let kg = crate::bounds::gravity_jacobian(plant, q);
        Self {
            q: *q,
            mass: plant.mass_matrix(q),
            gravity_gradient: kg,
            damping: plant.viscous_friction(),
            gravity: plant.gravity(q),
        }
    }
}

/// Why a sampled-data figure cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SampledError {
    /// A setting the model needs is not usable (non-finite, `M` singular, `T <= 0`).
    #[error("sampled-data model: {0}")]
    Model(&'static str),
    /// The eigenvalue iteration did not converge (should not happen for finite matrices).
    #[error("sampled-data model: the eigenvalues of the closed loop did not converge")]
    Eigen,
}

/// Exact zero-order-hold discretisation of `x' = A x + B u` over `t`: `(Ad, Bd)`, from the
/// exponential of the block matrix `[[A, B], [0, 0]] t` (Van Loan).
fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, t: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (a.nrows(), b.ncols());
    let mut big = DMatrix::<f64>::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * t));
    big.view_mut((0, n), (n, m)).copy_from(&(b * t));
    let e = big.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

/// The continuous-time plant of a linearisation: state `[e; e']`, input `u`.
fn plant_matrices<const N: usize>(
    lin: &Linearisation<N>,
) -> Result<(DMatrix<f64>, DMatrix<f64>), SampledError> {
    let minv = lin
        .mass
        .try_inverse()
        .filter(|m| m.iter().all(|x| x.is_finite()))
        .ok_or(SampledError::Model("the inertia matrix M(q) is singular"))?;
    let mut a = DMatrix::<f64>::zeros(2 * N, 2 * N);
    let mut b = DMatrix::<f64>::zeros(2 * N, N);
    let mk = -minv * lin.gravity_gradient;
    let md = -minv * Matrix::<N>::from_diagonal(&lin.damping);
    for i in 0..N {
        a[(i, N + i)] = 1.0;
        for j in 0..N {
            a[(N + i, j)] = mk[(i, j)];
            a[(N + i, N + j)] = md[(i, j)];
            b[(N + i, j)] = minv[(i, j)];
        }
    }
    Ok((a, b))
}

/// The state of the discrete closed loop has `4 N + delay N` components:
/// `[e (N), e' (N), w (N), j (N), u(k-1), ..., u(k-delay)]`.
pub fn closed_loop_size<const N: usize>(delay: u32) -> usize {
    (4 + delay as usize) * N
}

/// The model needs finite gains and `T > 0`; unlike [`RegulatorConfig::validate`] it takes a
/// forward-Euler filter with `a T >= 2` (the scan of periods goes there: it is unstable).
fn check_config<const N: usize>(cfg: &RegulatorConfig<N>) -> Result<f64, SampledError> {
    let t = cfg.sample_period;
    if !(t.is_finite() && t > 0.0) {
        return Err(SampledError::Model(
            "the sample period must be finite and > 0",
        ));
    }
    let finite = |v: &Vector<N>| v.iter().all(|x| x.is_finite());
    if !(cfg.lambda.is_finite()
        && finite(&cfg.kp)
        && finite(&cfg.ki)
        && finite(&cfg.kd)
        && finite(&cfg.a)
        && finite(&cfg.b))
    {
        return Err(SampledError::Model("the gains must be finite"));
    }
    let sat = cfg
        .saturation()
        .map_err(|_| SampledError::Model("the saturated function's settings are invalid"))?;
    Ok(sat.max_slope())
}

/// The torque deviation of a sample from the loop's state `[e, e', w, j, ...]` (`size`
/// columns): `u = -(Kp + Ki) e - Ki j - Kd (w + B e)`.
fn torque_row<const N: usize>(cfg: &RegulatorConfig<N>, size: usize) -> DMatrix<f64> {
    let mut f = DMatrix::<f64>::zeros(N, size);
    for i in 0..N {
        f[(i, i)] = -(cfg.kp[i] + cfg.ki[i]) - cfg.kd[i] * cfg.b[i];
        f[(i, 2 * N + i)] = -cfg.kd[i];
        f[(i, 3 * N + i)] = -cfg.ki[i];
    }
    f
}

/// The discrete closed loop at the regulator's `sample_period`, linearised at `lin`, with the
/// torque applied `delay` samples after its measurement (0: within the same period).
pub fn closed_loop_matrix<const N: usize>(
    lin: &Linearisation<N>,
    cfg: &RegulatorConfig<N>,
    delay: u32,
) -> Result<DMatrix<f64>, SampledError> {
    let slope = check_config(cfg)?;
    let t = cfg.sample_period;
    let (ac, bc) = plant_matrices(lin)?;
    let (ad, bd) = zoh(&ac, &bc, t);
    let d = delay as usize;
    let size = closed_loop_size::<N>(delay);
    // u = F z: the torque deviation computed at this sample
    let f = torque_row(cfg, size);
    let mut m = DMatrix::<f64>::zeros(size, size);
    // plant: x+ = Ad x + Bd u_applied, u_applied = u(k) (delay 0) or the oldest buffered one
    m.view_mut((0, 0), (2 * N, 2 * N)).copy_from(&ad);
    if d == 0 {
        let bf = &bd * &f;
        let mut top = m.view_mut((0, 0), (2 * N, size));
        top += bf;
    } else {
        m.view_mut((0, (4 + d - 1) * N), (2 * N, N)).copy_from(&bd);
    }
    for i in 0..N {
        // filter: w+ = phi w - gamma e
        let phi = match cfg.discretisation {
            Discretisation::ForwardEuler => 1.0 - cfg.a[i] * t,
            Discretisation::ZeroOrderHold => (-cfg.a[i] * t).exp(),
        };
        m[(2 * N + i, 2 * N + i)] = phi;
        m[(2 * N + i, i)] = -(1.0 - phi) * cfg.b[i];
        // integral: j+ = j + T lambda s'(0) e
        m[(3 * N + i, 3 * N + i)] = 1.0;
        m[(3 * N + i, i)] = t * cfg.lambda * slope;
    }
    if d > 0 {
        // the newest buffered torque is this sample's; the others shift by one
        m.view_mut((4 * N, 0), (N, size)).copy_from(&f);
        for k in 1..d {
            for i in 0..N {
                m[((4 + k) * N + i, (4 + k - 1) * N + i)] = 1.0;
            }
        }
    }
    if m.iter().all(|x| x.is_finite()) {
        Ok(m)
    } else {
        Err(SampledError::Model(
            "the closed loop has non-finite entries",
        ))
    }
}

/// The continuous-time closed loop (the paper's loop, linearised): its largest real part of
/// an eigenvalue (1/s); negative means locally stable without sampling.
pub fn continuous_abscissa<const N: usize>(
    lin: &Linearisation<N>,
    cfg: &RegulatorConfig<N>,
) -> Result<f64, SampledError> {
    let slope = check_config(cfg)?;
    let (ac, bc) = plant_matrices(lin)?;
    let size = 4 * N;
    let f = torque_row(cfg, size);
    let mut m = DMatrix::<f64>::zeros(size, size);
    m.view_mut((0, 0), (2 * N, 2 * N)).copy_from(&ac);
    let bf = &bc * &f;
    let mut top = m.view_mut((0, 0), (2 * N, size));
    top += bf;
    for i in 0..N {
        // w' = -a w - a b e, j' = lambda s'(0) e
        m[(2 * N + i, 2 * N + i)] = -cfg.a[i];
        m[(2 * N + i, i)] = -cfg.a[i] * cfg.b[i];
        m[(3 * N + i, i)] = cfg.lambda * slope;
    }
    match eigenvalues(&m) {
        Ok(ev) => Ok(ev.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max)),
        // the abscissa is the log of the radius of exp(m) (over a unit of time)
        Err(_) => Ok(gelfand_radius(&m.exp())?.ln()),
    }
}

/// `D^-1 m D` with `D` diagonal powers of 2 that even out the row and column norms
/// (Parlett-Reinsch balancing, as LAPACK's gebal): the same eigenvalues, computed more
/// reliably for a loop whose states differ by orders of magnitude (rad against N m).
fn balanced(m: &DMatrix<f64>) -> DMatrix<f64> {
    let mut a = m.clone();
    let n = a.nrows();
    for _sweep in 0..100 {
        let mut done = true;
        for i in 0..n {
            let (mut c, mut r) = (0.0f64, 0.0f64);
            for j in 0..n {
                if j != i {
                    c += a[(j, i)].abs();
                    r += a[(i, j)].abs();
                }
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let total = c + r;
            let mut f = 1.0;
            while c < r / 2.0 {
                c *= 2.0;
                r /= 2.0;
                f *= 2.0;
            }
            while c >= r * 2.0 {
                c /= 2.0;
                r *= 2.0;
                f /= 2.0;
            }
            if c + r < 0.95 * total {
                done = false;
                for j in 0..n {
                    a[(i, j)] /= f;
                    a[(j, i)] *= f;
                }
            }
        }
        if done {
            break;
        }
    }
    a
}

/// Iterations of the Schur decomposition before the fallback (it converges in a few dozen
/// per eigenvalue when it does).
const SCHUR_ITERATIONS: usize = 3_000;

fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, SampledError> {
    let schur = nalgebra::linalg::Schur::try_new(balanced(m), f64::EPSILON, SCHUR_ITERATIONS)
        .ok_or(SampledError::Eigen)?;
    let ev = schur.complex_eigenvalues();
    if ev.iter().all(|z| z.re.is_finite() && z.im.is_finite()) {
        Ok(ev.iter().copied().collect())
    } else {
        Err(SampledError::Eigen)
    }
}

/// The spectral radius as the limit of `|m^k|^(1/k)` (Gelfand), by 40 squarings, each
/// normalised: the fallback when the eigenvalue iteration does not converge.
fn gelfand_radius(m: &DMatrix<f64>) -> Result<f64, SampledError> {
    let mut a = balanced(m);
    // ln |m^(2^k)| / 2^k accumulates as the norms of the rescaled squares
    let mut log_radius = 0.0f64;
    let mut weight = 1.0f64;
    for _ in 0..40 {
        let norm = a.norm();
        if !norm.is_finite() {
            return Err(SampledError::Eigen);
        }
        if norm == 0.0 {
            return Ok(0.0);
        }
        a /= norm;
        log_radius += weight * norm.ln();
        a = &a * &a;
        weight /= 2.0;
    }
    let norm = a.norm();
    if norm.is_finite() && norm > 0.0 {
        log_radius += weight * norm.ln();
    }
    Ok(log_radius.exp())
}

/// Largest modulus of an eigenvalue of `m`.
pub fn spectral_radius(m: &DMatrix<f64>) -> Result<f64, SampledError> {
    match eigenvalues(m) {
        Ok(ev) => Ok(ev.iter().map(|z| z.norm()).fold(0.0, f64::max)),
        Err(_) => gelfand_radius(m),
    }
}

/// The spectral radius of the discrete closed loop at period `t` (s) instead of the
/// configured one.
pub fn radius_at<const N: usize>(
    lin: &Linearisation<N>,
    cfg: &RegulatorConfig<N>,
    delay: u32,
    t: f64,
) -> Result<f64, SampledError> {
    let mut c = *cfg;
    c.sample_period = t;
    spectral_radius(&closed_loop_matrix(lin, &c, delay)?)
}

/// How far the stable sample periods reach (s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", content = "period")]
pub enum LargestPeriod {
    /// Unstable already at the smallest period scanned (`T/1000`): the linearised loop is
    /// unstable without sampling too.
    None,
    /// Stable from the smallest period scanned up to this one (s, found by bisection),
    /// unstable just above it.
    Bounded(f64),
    /// Stable on the whole scan, up to this period (s): at least this much.
    AtLeast(f64),
}

impl LargestPeriod {
    /// Whether `t` (s) is within the stable interval.
    pub fn admits(&self, t: f64) -> bool {
        match *self {
            LargestPeriod::None => false,
            LargestPeriod::Bounded(x) | LargestPeriod::AtLeast(x) => t <= x,
        }
    }
}

/// Scan ratio between neighbouring periods (`10^(1/10)`, 10 per decade).
const SCAN_RATIO: f64 = 1.258_925_411_794_167_2;
/// Periods scanned: `T/1000` to `1000 T`.
const SCAN_DECADES: i32 = 3;
/// Bisection steps at the first crossing (relative precision about `0.26 / 2^30`).
const BISECTION_STEPS: usize = 30;

/// The largest sample period of the stable interval that starts at small periods, for the
/// gains of `cfg` (the regulator's discretisation re-derived at each period).
pub fn largest_stable_period<const N: usize>(
    lin: &Linearisation<N>,
    cfg: &RegulatorConfig<N>,
    delay: u32,
) -> Result<LargestPeriod, SampledError> {
    let t0 = cfg.sample_period;
    let steps = 10 * SCAN_DECADES;
    let period = |k: i32| t0 * SCAN_RATIO.powi(k);
    let stable = |t: f64| radius_at(lin, cfg, delay, t).map(|r| r < 1.0);
    if !stable(period(-steps))? {
        return Ok(LargestPeriod::None);
    }
    let mut lo = period(-steps);
    for k in (-steps + 1)..=steps {
        let t = period(k);
        if stable(t)? {
            lo = t;
            continue;
        }
        let mut hi = t;
        for _ in 0..BISECTION_STEPS {
            let mid = (lo * hi).sqrt();
            if stable(mid)? {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        return Ok(LargestPeriod::Bounded(lo));
    }
    Ok(LargestPeriod::AtLeast(lo))
}

/// Which configuration a [`SampledPoint`] is linearised at.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", content = "fraction")]
pub enum Where {
    /// The equilibrium `q = q_d`: the local result proper.
    Setpoint,
    /// A configuration the move passes, at this fraction of the way from the start to `q_d`:
    /// the model frozen there (a heuristic, not an equilibrium).
    Move(f64),
}

/// The sampled-data figures at one configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SampledPoint<const N: usize> {
    /// The configuration (rad) and what it is.
    pub at: Where,
    /// The linearisation there.
    pub linearisation: Linearisation<N>,
    /// Spectral radius of the discrete closed loop at the configured `T`; `< 1` is stable.
    pub radius: f64,
    /// `1 - radius`: how far inside the unit circle the slowest mode is.
    pub margin: f64,
    /// Time constant of the slowest discrete mode, `-T / ln(radius)` (s); infinite if unstable.
    pub slowest_time_constant: f64,
    /// Largest real part of the continuous-time closed loop's eigenvalues (1/s).
    pub continuous_abscissa: f64,
    /// The stable interval of sample periods.
    pub largest_period: LargestPeriod,
}

impl<const N: usize> SampledPoint<N> {
    /// Stable at the configured `T`.
    pub fn stable(&self) -> bool {
        self.radius < 1.0
    }
}

/// The sampled-data analysis of a set of gains on a robot (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampledAnalysis<const N: usize> {
    /// The regulator analysed (gains, `T`, discretisation).
    pub regulator: RegulatorConfig<N>,
    /// The configured sample period `T` (s).
    pub sample_period: f64,
    /// Samples between a measurement and the torque it gives (the bus's delay).
    pub delay_samples: u32,
    /// The regulator's discretisation.
    pub discretisation: Discretisation,
    /// The holding torque `G(q_d)` (N m).
    pub holding_torque: Vector<N>,
    /// The smallest torque limit per joint (regulator's and actuator's; N m), if any.
    pub torque_limit: Option<Vector<N>>,
    /// At `q_d` first, then the configurations along the move.
    pub points: Vec<SampledPoint<N>>,
}

impl<const N: usize> SampledAnalysis<N> {
    /// The figures at `q_d`.
    pub fn setpoint(&self) -> &SampledPoint<N> {
        &self.points[0]
    }

    /// Whether `G(q_d)` is within the torque limits, so the equilibrium can be held unclamped.
    pub fn holds_within_limit(&self) -> bool {
        match &self.torque_limit {
            None => true,
            Some(l) => (0..N).all(|j| self.holding_torque[j].abs() < l[j]),
        }
    }

    /// Locally stable at the configured `T` at `q_d` and, frozen, along the move, with the
    /// holding torque within the limits.
    pub fn stable(&self) -> bool {
        self.holds_within_limit() && self.points.iter().all(|p| p.stable())
    }

    /// The smallest largest-stable period over the configurations analysed.
    pub fn largest_period(&self) -> LargestPeriod {
        let mut out = LargestPeriod::AtLeast(f64::INFINITY);
        for p in &self.points {
            out = match (out, p.largest_period) {
                (LargestPeriod::None, _) | (_, LargestPeriod::None) => LargestPeriod::None,
                (LargestPeriod::Bounded(a), LargestPeriod::Bounded(b)) => {
                    LargestPeriod::Bounded(a.min(b))
                }
                (LargestPeriod::Bounded(a), LargestPeriod::AtLeast(b))
                | (LargestPeriod::AtLeast(b), LargestPeriod::Bounded(a)) => {
                    if a <= b {
                        LargestPeriod::Bounded(a)
                    } else {
                        LargestPeriod::AtLeast(b)
                    }
                }
                (LargestPeriod::AtLeast(a), LargestPeriod::AtLeast(b)) => {
                    LargestPeriod::AtLeast(a.min(b))
                }
            };
        }
        out
    }

    /// The point with the largest spectral radius.
    pub fn worst(&self) -> &SampledPoint<N> {
        self.points
            .iter()
            .max_by(|a, b| a.radius.total_cmp(&b.radius))
            .expect("at least the setpoint")
    }
}

/// Configurations along the move from `start` to `setpoint` analysed besides `q_d`: the
/// start and the quarter points (the `[approach]` trapezoid and the paper's step both go
/// along this segment in joint space, the step only roughly).
pub const MOVE_FRACTIONS: [f64; 4] = [0.0, 0.25, 0.5, 0.75];

/// Analyses `cfg` on `plant` at `q_d` and along the straight move from `start` (skipped when
/// `start` is `q_d`), with `delay` samples of bus delay and the torque limits `torque_limit`.
pub fn analyse<P: Plant<N> + ?Sized, const N: usize>(
    plant: &P,
    cfg: &RegulatorConfig<N>,
    start: &Vector<N>,
    delay: u32,
    torque_limit: Option<Vector<N>>,
) -> Result<SampledAnalysis<N>, SampledError> {
    let qd = cfg.setpoint;
    let mut wheres = vec![Where::Setpoint];
    if (start - qd).amax() > 1e-9 {
        wheres.extend(MOVE_FRACTIONS.iter().map(|&f| Where::Move(f)));
    }
    let mut points = Vec::with_capacity(wheres.len());
    for w in wheres {
        let q = match w {
            Where::Setpoint => qd,
            Where::Move(f) => start + (qd - start) * f,
        };
        let lin = Linearisation::of(plant, &q);
        let radius = spectral_radius(&closed_loop_matrix(&lin, cfg, delay)?)?;
        let slowest = if radius < 1.0 && radius > 0.0 {
            -cfg.sample_period / radius.ln()
        } else if radius == 0.0 {
            0.0
        } else {
            f64::INFINITY
        };
        points.push(SampledPoint {
            at: w,
            linearisation: lin,
            radius,
            margin: 1.0 - radius,
            slowest_time_constant: slowest,
            continuous_abscissa: continuous_abscissa(&lin, cfg)?,
            largest_period: largest_stable_period(&lin, cfg, delay)?,
        });
    }
    Ok(SampledAnalysis {
        regulator: *cfg,
        sample_period: cfg.sample_period,
        delay_samples: delay,
        discretisation: cfg.discretisation,
        // points[0] is q_d
        holding_torque: points[0].linearisation.gravity,
        torque_limit,
        points,
    })
}

/// The smaller of two optional per-joint limits.
pub fn tighter_limit<const N: usize>(
    a: Option<Vector<N>>,
    b: Option<Vector<N>>,
) -> Option<Vector<N>> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.inf(&b)),
        (a, None) => a,
        (None, b) => b,
    }
}

/// How one nonlinear run at `T` ended ([`simulated_run`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind")]
pub enum RunOutcome {
    /// Within `tol` of `q_d` on every joint from `at` (s) to the end of the run.
    Settled {
        /// Settling time (s).
        at: f64,
    },
    /// Bounded, but not within `tol` at the end (still settling, or stuck by friction).
    Unsettled {
        /// Largest `|q_i - q_d,i|` at the end (rad).
        final_error: f64,
    },
    /// The error left the divergence bound, or the state stopped being finite.
    Diverged {
        /// When (s).
        at: f64,
        /// The joint (0-based).
        joint: usize,
        /// Its error `|q - q_d|` (rad); infinite when no longer finite.
        error: f64,
    },
    /// The simulation refused to go on (its error in words).
    Failed {
        /// What the simulation said.
        reason: String,
    },
}

/// One nonlinear closed-loop run at the configured `T`, with the configured sensor,
/// actuator (torque limits, bus delay and quantisation) and move.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimulatedRun<const N: usize> {
    /// Initial positions (rad); the robot starts at rest.
    pub start: Vector<N>,
    /// How it ended.
    pub outcome: RunOutcome,
    /// Largest commanded `|tau_i|` per joint (N m).
    pub peak_torque: Vector<N>,
    /// Samples at which some joint's commanded torque was at its limit (clamped).
    pub clamped_samples: usize,
    /// Samples run.
    pub samples: usize,
}

impl<const N: usize> SimulatedRun<N> {
    /// The run diverged or failed.
    pub fn diverged(&self) -> bool {
        matches!(
            self.outcome,
            RunOutcome::Diverged { .. } | RunOutcome::Failed { .. }
        )
    }
}

/// Default divergence bound of [`simulated_run`]: an error beyond this many rad on a joint.
pub const DIVERGENCE_BOUND: f64 = 100.0;

/// Runs `cl` (at its initial state) for `samples` samples, and says whether it settles to
/// `tol` (rad), stays bounded or leaves `bound` (rad). `limit` is the torque limit the
/// regulator clamps to (N m), for counting clamped samples. Stops at the first sample beyond
/// the bound, so a diverging run costs little.
pub fn simulated_run<P: Plant<N>, const N: usize>(
    mut cl: ofpid_plant::ClosedLoop<P, N>,
    samples: usize,
    tol: f64,
    bound: f64,
    limit: Option<Vector<N>>,
) -> SimulatedRun<N> {
    let start = cl.robot().q();
    let target = cl
        .approach()
        .map_or(cl.regulator().config().setpoint, |a| *a.target());
    let mut peak = Vector::<N>::zeros();
    let mut clamped = 0;
    let mut last_out: Option<f64> = Some(0.0);
    let mut final_error = f64::INFINITY;
    let mut ran = 0;
    for _ in 0..samples {
        let x = match cl.step() {
            Ok(x) => x,
            Err(ofpid_plant::SimError::Diverged {
                t, joint, value, ..
            }) => {
                return SimulatedRun {
                    start,
                    outcome: RunOutcome::Diverged {
                        at: t,
                        joint,
                        error: value.abs(),
                    },
                    peak_torque: peak,
                    clamped_samples: clamped,
                    samples: ran,
                }
            }
            Err(e) => {
                return SimulatedRun {
                    start,
                    outcome: RunOutcome::Failed {
                        reason: e.to_string(),
                    },
                    peak_torque: peak,
                    clamped_samples: clamped,
                    samples: ran,
                }
            }
        };
        ran += 1;
        // the error to the final setpoint q_d, not to the move's moving one
        let e = x.q - target;
        // the largest error, NaN first (a NaN compares false, so it is taken as the worst)
        let (joint, worst) =
            e.iter()
                .map(|v| v.abs())
                .enumerate()
                .fold((0, 0.0f64), |(j, m), (i, v)| {
                    if v > m || v.is_nan() {
                        (i, v)
                    } else {
                        (j, m)
                    }
                });
        if worst.is_nan() || worst > bound {
            return SimulatedRun {
                start,
                outcome: RunOutcome::Diverged {
                    at: x.t,
                    joint,
                    error: worst,
                },
                peak_torque: peak,
                clamped_samples: clamped,
                samples: ran,
            };
        }
        peak = peak.sup(&x.tau.abs());
        if let Some(l) = &limit {
            if (0..N).any(|j| x.tau[j].abs() >= l[j] * (1.0 - 1e-12)) {
                clamped += 1;
            }
        }
        final_error = worst;
        if worst >= tol {
            last_out = None;
        } else if last_out.is_none() {
            last_out = Some(x.t);
        }
    }
    let outcome = match last_out {
        Some(at) if ran > 0 => RunOutcome::Settled { at },
        _ => RunOutcome::Unsettled { final_error },
    };
    SimulatedRun {
        start,
        outcome,
        peak_torque: peak,
        clamped_samples: clamped,
        samples: ran,
    }
}

/// Seeded random starts for [`simulated_run`]: positions uniform on `[-pi, pi)` per joint,
/// narrowed to `limits` where a joint has them (rad), reproducible from `seed`.
pub fn random_starts<const N: usize>(
    count: usize,
    seed: u64,
    limits: &[Option<(f64, f64)>; N],
) -> Vec<Vector<N>> {
    use rand::Rng;
    let mut rng = crate::sampling::rng(seed, 0x5A4D_504C_4544);
    (0..count)
        .map(|_| {
            Vector::<N>::from_fn(|j, _| {
                let (lo, hi) = match limits[j] {
                    Some((lo, hi)) => (
                        lo.max(-core::f64::consts::PI),
                        hi.min(core::f64::consts::PI),
                    ),
                    None => (-core::f64::consts::PI, core::f64::consts::PI),
                };
                if hi > lo {
                    rng.gen_range(lo..hi)
                } else {
                    lo
                }
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bounds::paper_arm_without_coulomb;
    use ofpid_plant::{ActuatorConfig, ClosedLoop, RobotSim, Sensor, SensorConfig};

    /// A unit mass on a spring-free joint with damping `d`: no gravity.
    #[derive(Debug, Clone, Copy)]
    struct Inertia {
        m: f64,
        d: f64,
    }
    impl Plant<1> for Inertia {
        fn mass_matrix(&self, _: &Vector<1>) -> Matrix<1> {
            Matrix::<1>::new(self.m)
        }
        fn coriolis_matrix(&self, _: &Vector<1>, _: &Vector<1>) -> Matrix<1> {
            Matrix::<1>::zeros()
        }
        fn gravity(&self, _: &Vector<1>) -> Vector<1> {
            Vector::<1>::zeros()
        }
        fn potential_energy(&self, _: &Vector<1>) -> f64 {
            0.0
        }
        fn viscous_friction(&self) -> Vector<1> {
            Vector::<1>::new(self.d)
        }
        fn coulomb_friction(&self) -> ofpid_plant::Coulomb<1> {
            ofpid_plant::Coulomb::zero()
        }
    }

    fn pd(kp: f64, kd: f64, t: f64) -> RegulatorConfig<1> {
        RegulatorConfig {
            sample_period: t,
            setpoint: Vector::<1>::zeros(),
            lambda: 1e-9,
            kp: Vector::<1>::new(kp - 1e-9),
            ki: Vector::<1>::new(1e-9),
            kd: Vector::<1>::new(kd),
            a: Vector::<1>::new(1e4),
            b: Vector::<1>::new(1e4),
            discretisation: Discretisation::ZeroOrderHold,
            ..RegulatorConfig::default()
        }
    }

    #[test]
    fn a_pure_inertia_under_p_control_matches_the_closed_form() {
        // m e'' = -k e(kT), held over T: e+ = e + T e' + T^2/(2m) u, e'+ = e' + T/m u, so
        // the loop is [[1 - k T^2/(2m), T], [-k T/m, 1]] with determinant 1 + k T^2/(2m):
        // a complex pair of modulus sqrt(det) > 1, a sampled P loop on an undamped inertia
        // is unstable at every T.
        let plant = Inertia { m: 2.0, d: 0.0 };
        let lin = Linearisation::of(&plant, &Vector::<1>::zeros());
        // Kd = 0, tiny integral: radius^2 ~ det = 1 + k T^2 / (2 m)
        let mut cfg = pd(50.0, 0.0, 0.01);
        cfg.ki = Vector::<1>::new(1e-12);
        cfg.lambda = 1e-12;
        let m = closed_loop_matrix(&lin, &cfg, 0).unwrap();
        let ad = m.view((0, 0), (2, 2)).into_owned();
        let k = 50.0;
        let t = 0.01;
        let expect = [[1.0 - k * t * t / 4.0, t], [-k * t / 2.0, 1.0]];
        for (i, row) in expect.iter().enumerate() {
            for (j, x) in row.iter().enumerate() {
                assert!((ad[(i, j)] - x).abs() < 1e-9, "{ad}");
            }
        }
        let r = spectral_radius(&m).unwrap();
        let det = 1.0 + k * t * t / 4.0;
        assert!((r - det.sqrt()).abs() < 1e-9, "{r} vs {}", det.sqrt());
    }

    #[test]
    fn the_fallback_radius_agrees_with_the_eigenvalues() {
        let arm = paper_arm_without_coulomb();
        let cfg = RegulatorConfig::paper();
        let lin = Linearisation::of(&arm, &cfg.setpoint);
        for t in [1e-4, 1e-3, 1e-2, 3e-2] {
            let mut c = cfg;
            c.sample_period = t;
            let m = closed_loop_matrix(&lin, &c, 1).unwrap();
            let a = spectral_radius(&m).unwrap();
            let b = gelfand_radius(&m).unwrap();
            assert!((a - b).abs() <= 1e-9 * a.max(1.0), "T {t}: {a} vs {b}");
        }
        // a non-normal Jordan block of radius 0.5
        let j = DMatrix::from_row_slice(3, 3, &[0.5, 1e3, 0.0, 0.0, 0.5, 1e3, 0.0, 0.0, 0.5]);
        assert!((gelfand_radius(&j).unwrap() - 0.5).abs() < 1e-9);
    }

    #[test]
    fn the_filter_is_forward_euler_or_zoh_as_configured() {
        let plant = Inertia { m: 1.0, d: 1.0 };
        let lin = Linearisation::of(&plant, &Vector::<1>::zeros());
        let mut cfg = pd(10.0, 1.0, 0.01);
        cfg.a = Vector::<1>::new(50.0);
        cfg.discretisation = Discretisation::ForwardEuler;
        let m = closed_loop_matrix(&lin, &cfg, 0).unwrap();
        assert!((m[(2, 2)] - 0.5).abs() < 1e-15);
        cfg.discretisation = Discretisation::ZeroOrderHold;
        let m = closed_loop_matrix(&lin, &cfg, 0).unwrap();
        assert!((m[(2, 2)] - (-0.5f64).exp()).abs() < 1e-15);
        // a forward-Euler filter with a T > 2 is unstable by itself
        cfg.discretisation = Discretisation::ForwardEuler;
        cfg.a = Vector::<1>::new(250.0);
        let r = spectral_radius(&closed_loop_matrix(&lin, &cfg, 0).unwrap()).unwrap();
        assert!(r >= 1.5 - 1e-9, "{r}");
    }

    /// Simulates the regulator of `ofpid-core` on the nonlinear plant from its equilibrium
    /// (the integral holding `G(q_d)`, the filter at rest) with joint 1 moved by `e0`, and
    /// returns the error's largest magnitude over the last tenth of `samples`, over `e0`.
    fn growth<P: Plant<N> + Clone, const N: usize>(
        plant: P,
        cfg: &RegulatorConfig<N>,
        delay: u32,
        e0: f64,
        samples: usize,
    ) -> f64 {
        let mut q0 = cfg.setpoint;
        q0[0] += e0;
        let g = plant.gravity(&cfg.setpoint);
        let robot = RobotSim::new(plant, ofpid_plant::PlantState::at_rest(q0)).unwrap();
        let act = ActuatorConfig {
            delay_samples: delay,
            ..ActuatorConfig::default()
        };
        let mut reg = ofpid_core::Regulator::new(*cfg).unwrap();
        // tau = -Ki I = G(q_d) at rest at q_d; v = qc + B q = 0
        reg.restore(ofpid_core::RegulatorState {
            integral: -g.component_div(&cfg.ki),
            qc: -cfg.b.component_mul(&q0),
            samples: 0,
            initialised: true,
        })
        .unwrap();
        let mut cl = ClosedLoop::new(
            reg,
            robot,
            Sensor::new(SensorConfig::default()).unwrap(),
            ofpid_plant::Actuator::new(act).unwrap(),
        );
        let mut last: f64 = 0.0;
        for k in 0..samples {
            let x = cl.step().unwrap();
            let e = x.error().abs().max();
            if !e.is_finite() || e > 1e3 {
                return f64::INFINITY;
            }
            if k >= samples - samples / 10 {
                last = last.max(e);
            }
        }
        last / e0
    }

    #[test]
    fn the_largest_stable_period_divides_converging_from_diverging_simulations() {
        // The paper's arm (no Coulomb), its gains with a stiff joint 2 so that sampling
        // matters at a few ms: the nonlinear loop, simulated from a small error, decays
        // below the largest stable period and grows above it.
        let arm = paper_arm_without_coulomb();
        let mut cfg = RegulatorConfig::paper();
        cfg.kp = Vector::<2>::new(5.0, 2000.0);
        let lin = Linearisation::of(&arm, &cfg.setpoint);
        for delay in [0, 1] {
            let LargestPeriod::Bounded(tmax) = largest_stable_period(&lin, &cfg, delay).unwrap()
            else {
                panic!("expected a bounded period")
            };
            assert!(tmax > 1e-4 && tmax < 0.05, "{tmax}");
            assert!(radius_at(&lin, &cfg, delay, 0.97 * tmax).unwrap() < 1.0);
            assert!(radius_at(&lin, &cfg, delay, 1.03 * tmax).unwrap() > 1.0);
            let mut below = cfg;
            below.sample_period = 0.8 * tmax;
            let mut above = cfg;
            above.sample_period = 1.25 * tmax;
            // the unstable mode grows by the radius per sample: run until it would grow 1e5-fold
            let r_above = radius_at(&lin, &cfg, delay, above.sample_period).unwrap();
            let n = ((1e5f64).ln() / r_above.ln()).ceil().min(50_000.0) as usize;
            let g_below = growth(arm, &below, delay, 1e-5, n);
            let g_above = growth(arm, &above, delay, 1e-5, n);
            assert!(
                g_below < 2.0,
                "delay {delay}: below {tmax}: growth {g_below}"
            );
            assert!(
                g_above > 100.0,
                "delay {delay}: above {tmax}: growth {g_above}"
            );
        }
        // a bus's delay shrinks the stable interval
        let d0 = largest_stable_period(&lin, &cfg, 0).unwrap();
        let d1 = largest_stable_period(&lin, &cfg, 1).unwrap();
        match (d0, d1) {
            (LargestPeriod::Bounded(a), LargestPeriod::Bounded(b)) => assert!(b < a, "{a} {b}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_paper_gains_are_stable_at_one_millisecond_and_the_analysis_says_where() {
        let arm = paper_arm_without_coulomb();
        let cfg = RegulatorConfig::paper();
        let a = analyse(&arm, &cfg, &Vector::<2>::zeros(), 0, None).unwrap();
        assert_eq!(a.points.len(), 1 + MOVE_FRACTIONS.len());
        assert_eq!(a.points[0].at, Where::Setpoint);
        assert!(a.stable(), "{:?}", a.worst());
        assert!(a.setpoint().continuous_abscissa < 0.0);
        assert!(a.largest_period().admits(1e-3));
        // holding torque G(q_d) against a limit below it: the equilibrium cannot be held
        let g = a.holding_torque;
        let low = analyse(&arm, &cfg, &Vector::<2>::zeros(), 0, Some(g.abs() * 0.5)).unwrap();
        assert!(!low.holds_within_limit() && !low.stable());
    }

    #[test]
    fn gravity_gradient_is_the_derivative_of_gravity() {
        let arm = paper_arm_without_coulomb();
        let q = Vector::<2>::new(0.3, -1.1);
        let lin = Linearisation::of(&arm, &q);
        let h = 1e-4;
        for j in 0..2 {
            let mut up = q;
            up[j] += h;
            let fd = (arm.gravity(&up) - arm.gravity(&q)) / h;
            for i in 0..2 {
                assert!(
                    (lin.gravity_gradient[(i, j)] - fd[i]).abs() < 1e-2,
                    "{} vs {}",
                    lin.gravity_gradient[(i, j)],
                    fd[i]
                );
            }
        }
        assert!((lin.gravity_gradient[(0, 1)] - lin.gravity_gradient[(1, 0)]).abs() < 1e-9);
    }
}
