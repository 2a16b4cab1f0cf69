//! Driver + virtual drive in lock-step over vcan reproduce `ofpid simulate` of the same
//! config sample by sample.
#![cfg(feature = "vcan_tests")]

mod common;

use common::*;
use ofpid_can::driver::Outcome;
use ofpid_can::sim;
use ofpid_can::virtual_drive::FaultPlan;
use ofpid_plant::TwoLinkArm;

#[test]
fn lockstep_reproduces_the_simulation_over_2_s() {
    let iface = "vcan0";
    require_can(iface);
    let setup = example();
    let dir = scratch("lockstep");
    let vd = Virtual::start(&setup, iface, FaultPlan::default(), false);
    let run = drive(&setup, iface, true, Some(2.0), &dir);
    vd.finish();
    eprintln!("{}", run.summary);
    assert_eq!(run.outcome, Outcome::Completed);

    // the same config through ofpid-plant's closed loop with the bus models
    let period = setup.controller.sample_period;
    let (sensor, actuator) = sim::bus_models(&setup.can, period, &setup.sensor, &setup.actuator).unwrap();
    let settings = ofpid_plant::SimSettings { duration: 2.0, ..setup.simulation };
    let simulated = ofpid_plant::simulate(&setup.controller, TwoLinkArm::new(setup.plant).unwrap(), &sensor, &actuator, &settings).unwrap();

    let (header, rows) = read_csv(&run.csv);
    assert_eq!(header[..5], ["t", "q1", "q2", "tau1", "tau2"]);
    assert_eq!(rows.len(), simulated.trace.samples.len(), "one CSV row per sample from t = 0 to 2 s");
    let mut worst = 0.0f64;
    for (row, s) in rows.iter().zip(&simulated.trace.samples) {
        assert!((row[0] - s.t).abs() < 1e-9, "t {} vs {}", row[0], s.t);
        for j in 0..2 {
            worst = worst.max((row[1 + j] - s.q[j]).abs());
            // the driver sees the encoder: identical to the simulated measurement
            assert!((row[1 + j] - s.q_measured[j]).abs() < 1e-12, "t {}: q{} bus {} sim {}", s.t, j + 1, row[1 + j], s.q_measured[j]);
            assert!((row[3 + j] - s.tau[j]).abs() < 1e-9, "t {}: tau{} bus {} sim {}", s.t, j + 1, row[3 + j], s.tau[j]);
        }
    }
    assert!(worst < 1e-6, "max |q_bus - q_sim| = {worst} rad");
    // and the arm really moved to the setpoint's neighbourhood
    let last = rows.last().unwrap();
    assert!((last[1] - setup.controller.setpoint[0]).abs() < 0.05, "q1(2 s) = {}", last[1]);
}
