//! Call-sequence fuzz of both FMUs through the C ABI.
//!
//! Each sequence (seed) runs in a child process (this test binary re-executed with
//! `OFPID_FMU_FUZZ_SEED` set), so that a crash (signal, abort) or a hang is caught: the parent
//! kills a child that has not finished after a generous timeout and fails with its seed and
//! the last calls it made (a trace file). A sequence is about 100 random calls, legal and
//! illegal: the whole life cycle in any order, `fmi2Set*`/`fmi2Get*` with random value
//! references and values (NaN, infinities, huge, subnormal, negative zero, ordinary), steps
//! of random size (1e300, 1e-300, NaN, negative, `T / k`) from the right or a wrong time, FMU
//! states serialised and restored with bit flips, truncations, random bytes, and flips with
//! the checksum recomputed (any value of any field), debug logging, statuses.
//!
//! The child asserts that no `fmi2GetReal` (nor `fmi2GetRealStatus`) returns a non-finite
//! value with `fmi2OK`, and that every call returns a legal status; the FMU's
//! `catch_unwind` would turn a panic into `fmi2Fatal`, which is a failure here too.
//!
//! `cargo test -p ofpid-fmu --test fuzz` runs 300 sequences (CI);
//! `OFPID_FMU_FUZZ_SEQUENCES=10000 cargo test --release -p ofpid-fmu --test fuzz` a longer
//! run, `OFPID_FMU_FUZZ_FIRST=S` starts at seed S (to replay one: `..._SEQUENCES=1`),
//! `OFPID_FMU_FUZZ_TIMEOUT=s` sets the per-sequence timeout (60 s).
mod common;

use common::*;
use ofpid_fmu::bytes::fnv1a64;
use ofpid_fmu::ffi::*;
use std::ffi::{c_int, CString};
use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// splitmix64: small, seedable, good enough to pick calls.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn chance(&mut self, percent: u64) -> bool {
        self.below(100) < percent
    }
    fn pick<T: Copy>(&mut self, xs: &[T]) -> T {
        xs[self.below(xs.len() as u64) as usize]
    }
    /// A value of any kind: special, huge, subnormal, or ordinary of any sign and scale.
    fn real(&mut self) -> f64 {
        match self.below(10) {
            0 => self.pick(&[
                f64::NAN,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::MAX,
                f64::MIN,
                f64::MIN_POSITIVE,
                5e-324,
                -0.0,
                0.0,
                1e308,
                -1e308,
                1e-300,
                1e300,
            ]),
            1 => f64::from_bits(self.next()),
            2 => (self.next() as f64 / u64::MAX as f64 - 0.5) * 10f64.powi(self.below(40) as i32),
            _ => (self.next() as f64 / u64::MAX as f64 - 0.5) * 4.0,
        }
    }
    fn step_size(&mut self, period: f64) -> f64 {
        match self.below(8) {
            0 => self.real(),
            1 => self.pick(&[1e300, 1e-300, f64::NAN, -1e-3, 0.0, 1e4, 5e-324]),
            2 => period / (1 + self.below(7)) as f64,
            3 => period * (1 + self.below(20)) as f64,
            _ => period,
        }
    }
}

/// The child's trace: one line per call, flushed, so that the parent can show the last calls
/// of a child it had to kill.
struct Trace(std::fs::File);

impl Trace {
    fn line(&mut self, s: impl AsRef<str>) {
        let _ = writeln!(self.0, "{}", s.as_ref());
        let _ = self.0.flush();
    }
}

fn legal(status: fmi2Status) -> bool {
    // Synchronous steps: fmi2Pending never; fmi2Fatal only after a caught panic (a bug).
    (fmi2OK..=fmi2Error).contains(&status)
}

/// One random call sequence on one FMU (controller or arm, drawn from the seed).
fn sequence(seed: u64, trace: &mut Trace) {
    let mut r = Rng(seed);
    let is_arm = r.chance(50);
    let api = if is_arm { arm() } else { controller() };
    let vars = if is_arm {
        ofpid_fmu::arm::variables()
    } else {
        ofpid_fmu::controller::variables(2)
    };
    let nvars = vars.len() as u32;
    let log = Box::<Log>::default();
    let cb = callbacks(&log);
    let guid = CString::new(api.guid.clone()).unwrap();
    let name = CString::new("fuzz").unwrap();
    let instantiate = |logging: bool| unsafe {
        (api.instantiate)(
            name.as_ptr(),
            fmi2CoSimulation,
            guid.as_ptr(),
            std::ptr::null(),
            &cb,
            0,
            logging as c_int,
        )
    };
    let mut c = instantiate(r.chance(30));
    assert!(!c.is_null());
    let mut t = 0.0f64;
    let mut period = 1e-3;
    let mut states: Vec<Vec<u8>> = Vec::new();
    // Most sequences start legally (set up, initialise, exit) so that the random calls
    // after it reach the stepping state; the rest start anywhere.
    let mut script: Vec<u64> = if r.chance(80) {
        vec![0, 1, 5, 2]
    } else {
        vec![]
    };
    let calls = 60 + r.below(80);
    for k in 0..calls {
        let what = if !script.is_empty() {
            script.remove(0)
        } else {
            match r.below(30) {
                x @ 0..=21 => x,
                22..=25 => 12, // more steps
                _ => 7,        // and more reads
            }
        };
        if what == 4 && r.chance(60) {
            script = vec![0, 1, 2];
        }
        trace.line(format!("seed {seed} call {k}: op {what} (t = {t})"));
        let status = unsafe {
            match what {
                0 => {
                    let start = if r.chance(70) { 0.0 } else { r.real() };
                    let s = (api.setup_experiment)(
                        c,
                        r.chance(50) as c_int,
                        r.real(),
                        start,
                        r.chance(40) as c_int,
                        if r.chance(50) { r.real() } else { 0.05 },
                    );
                    if s == fmi2OK {
                        t = start;
                    }
                    s
                }
                1 => (api.enter_initialization_mode)(c),
                2 => (api.exit_initialization_mode)(c),
                3 => (api.terminate)(c),
                4 => {
                    t = 0.0;
                    (api.reset)(c)
                }
                5 | 6 => {
                    let n = r.below(4) as usize;
                    let vr: Vec<u32> = (0..n).map(|_| r.below(nvars as u64 + 2) as u32).collect();
                    let v: Vec<f64> = (0..n).map(|_| r.real()).collect();
                    let s = (api.set_real)(c, vr.as_ptr(), n, v.as_ptr());
                    for (&x, &y) in vr.iter().zip(&v) {
                        let name = vars.get(x as usize).map(|v| v.name.as_str());
                        if s == fmi2OK && (name == Some("sample_period") || name == Some("substep"))
                        {
                            period = y;
                        }
                    }
                    s
                }
                7..=9 => {
                    let n = 1 + r.below(6) as usize;
                    let vr: Vec<u32> = (0..n).map(|_| r.below(nvars as u64 + 1) as u32).collect();
                    let mut v = vec![0.0f64; n];
                    let s = (api.get_real)(c, vr.as_ptr(), n, v.as_mut_ptr());
                    if s == fmi2OK {
                        assert!(
                            v.iter().all(|x| x.is_finite()),
                            "seed {seed}: fmi2GetReal {vr:?} = {v:?} with fmi2OK"
                        );
                    }
                    s
                }
                10 => {
                    let vr = [r.below(nvars as u64 + 1) as u32];
                    let v = [r.next() as i32];
                    if r.chance(50) {
                        (api.set_integer)(c, vr.as_ptr(), 1, v.as_ptr())
                    } else {
                        (api.set_boolean)(c, vr.as_ptr(), 1, v.as_ptr())
                    }
                }
                11 => {
                    let vr = [r.below(nvars as u64 + 1) as u32];
                    let mut v = [0 as c_int];
                    if r.chance(50) {
                        (api.get_integer)(c, vr.as_ptr(), 1, v.as_mut_ptr())
                    } else {
                        (api.get_boolean)(c, vr.as_ptr(), 1, v.as_mut_ptr())
                    }
                }
                12..=15 => {
                    let from = if r.chance(85) { t } else { r.real() };
                    let h = r.step_size(if period.is_finite() { period } else { 1e-3 });
                    let s = (api.do_step)(c, from, h, 1);
                    if s == fmi2OK {
                        t = from + h;
                    }
                    s
                }
                16 => {
                    let mut st: fmi2FMUstate = std::ptr::null_mut();
                    let s = (api.get_fmu_state)(c, &mut st);
                    if s == fmi2OK {
                        let mut n = 0usize;
                        assert_eq!((api.serialized_fmu_state_size)(c, st, &mut n), fmi2OK);
                        let mut buf = vec![0u8; n];
                        let s2 = (api.serialize_fmu_state)(c, st, buf.as_mut_ptr() as *mut i8, n);
                        assert_eq!(s2, fmi2OK);
                        states.push(buf);
                        if r.chance(50) {
                            assert_eq!((api.free_fmu_state)(c, &mut st), fmi2OK);
                        }
                    }
                    s
                }
                17 | 18 if !states.is_empty() => {
                    let mut bytes = states[r.below(states.len() as u64) as usize].clone();
                    match r.below(6) {
                        0 => {}
                        1 => {
                            let b = r.below(bytes.len() as u64 * 8) as usize;
                            bytes[b / 8] ^= 1 << (b % 8);
                        }
                        2 => bytes.truncate(r.below(bytes.len() as u64) as usize),
                        3 => {
                            for x in bytes.iter_mut() {
                                if r.chance(5) {
                                    *x = r.next() as u8;
                                }
                            }
                        }
                        _ => {
                            // A flip with the checksum made right: any value of one field.
                            let body = bytes.len() - 8;
                            for _ in 0..1 + r.below(3) {
                                let b = r.below(body as u64 * 8) as usize;
                                bytes[b / 8] ^= 1 << (b % 8);
                            }
                            let sum = fnv1a64(&bytes[..body]);
                            bytes[body..].copy_from_slice(&sum.to_le_bytes());
                        }
                    }
                    let mut st: fmi2FMUstate = std::ptr::null_mut();
                    let s = (api.deserialize_fmu_state)(
                        c,
                        bytes.as_ptr() as *const i8,
                        bytes.len(),
                        &mut st,
                    );
                    if s == fmi2OK {
                        let s2 = (api.set_fmu_state)(c, st);
                        assert!(legal(s2), "seed {seed}: fmi2SetFMUstate returned {s2}");
                        let mut last = f64::NAN;
                        if (api.get_real_status)(c, fmi2LastSuccessfulTime, &mut last) == fmi2OK {
                            assert!(last.is_finite(), "seed {seed}: time {last} with fmi2OK");
                            t = last;
                        }
                        if r.chance(50) {
                            assert_eq!((api.free_fmu_state)(c, &mut st), fmi2OK);
                        }
                    }
                    s
                }
                19 => {
                    let names = [
                        c"logCalls".as_ptr(),
                        c"logAll".as_ptr(),
                        c"logStatusWarning".as_ptr(),
                        c"nonsense".as_ptr(),
                    ];
                    let n = r.below(3) as usize;
                    let cats: Vec<_> = (0..n).map(|_| r.pick(&names)).collect();
                    (api.set_debug_logging)(c, r.chance(50) as c_int, n, cats.as_ptr())
                }
                20 => {
                    let mut v = f64::NAN;
                    let s = (api.get_real_status)(c, r.below(5) as i32, &mut v);
                    if s == fmi2OK {
                        assert!(v.is_finite(), "seed {seed}: real status {v} with fmi2OK");
                    }
                    s
                }
                _ => {
                    // A new instance (the old one freed with its states).
                    (api.free_instance)(c);
                    c = instantiate(r.chance(30));
                    assert!(!c.is_null());
                    t = 0.0;
                    period = 1e-3;
                    fmi2OK
                }
            }
        };
        assert!(
            legal(status),
            "seed {seed}: op {what} returned {status}: {:?}",
            log.take()
        );
        log.take();
    }
    unsafe { (api.free_instance)(c) };
}

/// The child side: runs one sequence when the parent asked for it, else nothing.
#[test]
fn fuzz_child() {
    let Ok(seed) = std::env::var("OFPID_FMU_FUZZ_SEED") else {
        return;
    };
    let seed: u64 = seed.parse().unwrap();
    let path = std::env::var("OFPID_FMU_FUZZ_TRACE").unwrap();
    let mut trace = Trace(std::fs::File::create(path).unwrap());
    sequence(seed, &mut trace);
    trace.line("done");
}

#[test]
fn call_sequences_never_hang_crash_or_return_non_finite_values_with_ok() {
    if std::env::var_os("OFPID_FMU_FUZZ_SEED").is_some() {
        return; // we are a child
    }
    let n: u64 = std::env::var("OFPID_FMU_FUZZ_SEQUENCES")
        .ok()
        .map(|v| {
            v.parse()
                .expect("OFPID_FMU_FUZZ_SEQUENCES must be a number")
        })
        .unwrap_or(300);
    let first: u64 = std::env::var("OFPID_FMU_FUZZ_FIRST")
        .ok()
        .map(|v| v.parse().expect("OFPID_FMU_FUZZ_FIRST must be a number"))
        .unwrap_or(0);
    let dir = fmu_dir().to_path_buf(); // built once here, not by every child
    let exe = std::env::current_exe().unwrap();
    let tmp = std::env::temp_dir().join(format!("ofpid-fmu-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    // A hang is caught by this generous timeout; a sequence normally takes milliseconds.
    let timeout = Duration::from_secs(
        std::env::var("OFPID_FMU_FUZZ_TIMEOUT")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(60),
    );
    let mut failures = Vec::new();
    for seed in first..first + n {
        let trace: PathBuf = tmp.join(format!("{seed}.trace"));
        let mut child = Command::new(&exe)
            .args(["--exact", "fuzz_child", "--nocapture", "--test-threads=1"])
            .env("OFPID_FMU_FUZZ_SEED", seed.to_string())
            .env("OFPID_FMU_FUZZ_TRACE", &trace)
            .env("OFPID_FMU_DIR", &dir)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let started = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break Some(s);
            }
            if started.elapsed() > timeout {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(2));
        };
        let text = std::fs::read_to_string(&trace).unwrap_or_default();
        let last: Vec<&str> = text.lines().rev().take(5).collect();
        match status {
            Some(s) if s.success() && text.ends_with("done\n") => {}
            Some(s) => {
                let mut err = String::new();
                if let Some(mut e) = child.stderr.take() {
                    let _ = std::io::Read::read_to_string(&mut e, &mut err);
                }
                let panic: Vec<&str> = err.lines().filter(|l| l.contains("seed")).collect();
                failures.push(format!(
                    "seed {seed}: child ended with {s}: {panic:?}; last calls {last:?}"
                ));
            }
            None => failures.push(format!(
                "seed {seed}: no answer after {timeout:?} (hang); last calls {last:?}"
            )),
        }
        let _ = std::fs::remove_file(&trace);
    }
    let _ = std::fs::remove_dir_all(&tmp);
    assert!(
        failures.is_empty(),
        "{} of {n} sequences failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
    println!("{n} call sequences from seed {first}: no hang, crash or non-finite fmi2OK");
}
