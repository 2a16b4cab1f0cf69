//! Physics of the integrator: accuracy, energy balance, stiction and the brake.

mod common;

use common::Block;
use ofpid_core::RegulatorConfig;
use ofpid_plant::{
    simulate, ActuatorConfig, ArmParams, ArmSim, Plant, PlantState, RobotSim, SensorConfig,
    SimSettings, TwoLinkArm, Vector,
};

type V2 = Vector<2>;

fn lossless() -> ArmParams {
    ArmParams {
        theta6: 0.0,
        theta7: 0.0,
        coulomb: false,
        ..ArmParams::paper()
    }
}

#[test]
fn energy_is_conserved_without_friction_and_damping() {
    let mut sim = ArmSim::from_params(
        lossless(),
        PlantState {
            q: V2::new(0.5, -0.3),
            dq: V2::new(1.0, -2.0),
        },
    )
    .unwrap();
    let e0 = sim.energy();
    let mut worst: f64 = 0.0;
    for _ in 0..2000 {
        sim.advance(&V2::zeros(), 1e-3).unwrap();
        worst = worst.max((sim.energy() - e0).abs());
    }
    assert!(sim.dq().norm() > 0.1, "the arm must keep swinging");
    assert!(worst < 1e-10, "energy drift {worst} J");
}

#[test]
fn energy_change_equals_the_work_of_a_held_torque() {
    let mut sim = ArmSim::from_params(lossless(), PlantState::at_rest(V2::new(0.2, 0.4))).unwrap();
    let e0 = sim.energy();
    let mut work = 0.0;
    for k in 0..2000 {
        let t = k as f64 * 1e-3;
        // A torque that changes every period; ZOH makes the work exact: tau_k . (q_{k+1} - q_k).
        let tau = V2::new(20.0 * (3.0 * t).sin(), -4.0 + 3.0 * (7.0 * t).cos());
        let q0 = sim.q();
        sim.advance(&tau, 1e-3).unwrap();
        work += tau.dot(&(sim.q() - q0));
    }
    let de = sim.energy() - e0;
    assert!(work.abs() > 1.0, "the test must do real work ({work} J)");
    assert!((de - work).abs() < 1e-9, "dE = {de} J, work = {work} J");
}

#[test]
fn halving_the_substep_changes_the_closed_loop_by_less_than_1e_9_rad() {
    let arm = TwoLinkArm::new(ArmParams {
        coulomb: false,
        ..ArmParams::paper()
    })
    .unwrap();
    let run = |substep: f64| {
        let settings = SimSettings {
            duration: 2.0,
            ..Default::default()
        }
        .fixed_rk4(substep);
        simulate(
            &RegulatorConfig::paper(),
            arm,
            &SensorConfig::default(),
            &ActuatorConfig::default(),
            &settings,
        )
        .unwrap()
        .trace
    };
    let (a, b) = (run(1e-5), run(5e-6));
    assert_eq!(a.samples.len(), 2001);
    let worst = a
        .samples
        .iter()
        .zip(&b.samples)
        .map(|(x, y)| (x.q - y.q).amax())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "max |q(h) - q(h/2)| = {worst} rad");
    // It moved: the arm reached the setpoint region.
    assert!((a.samples[2000].q - RegulatorConfig::paper().setpoint).amax() < 0.05);
}

fn at_rest(q: V2) -> ArmSim {
    ArmSim::from_params(ArmParams::paper(), PlantState::at_rest(q)).unwrap()
}

#[test]
fn stiction_holds_a_joint_below_its_level_exactly() {
    // At q = 0 gravity is zero, so the applied torque is the whole holding torque.
    // Joint 1's level is 7.170 N m positive, 8.049 N m negative; joint 2's 1.734 N m.
    for tau in [
        V2::new(7.1, 1.7),
        V2::new(-8.0, -1.7),
        V2::new(-7.5, 0.5),
        V2::zeros(),
    ] {
        let mut sim = at_rest(V2::zeros());
        assert_eq!(sim.stuck_joints(&tau), [true, true], "tau {tau:?}");
        for _ in 0..1000 {
            sim.advance(&tau, 1e-3).unwrap();
        }
        assert_eq!(sim.state(), PlantState::at_rest(V2::zeros()), "tau {tau:?}");
    }
    // Gravity below the level: the arm at q1 = 0.1 rad (G1 = 4.0 N m) is held by friction.
    let mut sim = at_rest(V2::new(0.1, 0.0));
    for _ in 0..1000 {
        sim.advance(&V2::zeros(), 1e-3).unwrap();
    }
    assert_eq!(sim.state(), PlantState::at_rest(V2::new(0.1, 0.0)));
}

#[test]
fn stiction_breaks_above_the_level_in_the_right_direction() {
    // Asymmetric joint 1: -7.5 N m holds (level 8.049), +7.5 N m breaks (level 7.170).
    let mut sim = at_rest(V2::zeros());
    sim.advance(&V2::new(7.5, 0.0), 0.1).unwrap();
    assert!(
        sim.q()[0] > 1e-4,
        "joint 1 must move positive: {:?}",
        sim.q()
    );
    let mut sim = at_rest(V2::zeros());
    sim.advance(&V2::new(-8.2, 0.0), 0.1).unwrap();
    assert!(
        sim.q()[0] < -1e-4,
        "joint 1 must move negative: {:?}",
        sim.q()
    );
    let mut sim = at_rest(V2::zeros());
    sim.advance(&V2::new(0.0, -1.8), 0.1).unwrap();
    assert!(
        sim.q()[1] < -1e-4,
        "joint 2 must move negative: {:?}",
        sim.q()
    );
    // Above the level a joint starts with exactly the Coulomb level as friction: M q'' = tau - f.
    let sim = at_rest(V2::zeros());
    let tau = V2::new(10.0, 0.0);
    let stuck = sim.stuck_joints(&tau);
    assert_eq!(stuck, [false, true]);
    // Joint 2 held, so joint 1 alone: m11 q1'' = 10 - 7.170.
    let m = TwoLinkArm::paper().mass_matrix(&V2::zeros());
    let a = sim.acceleration(&tau);
    assert!(
        (a[0] - (10.0 - 7.170) / m[(0, 0)]).abs() < 1e-12 && a[1] == 0.0,
        "{a:?}"
    );
}

#[test]
fn a_sliding_joint_comes_to_rest_and_stays_without_chatter() {
    let mut sim = ArmSim::from_params(
        ArmParams::paper(),
        PlantState {
            q: V2::zeros(),
            dq: V2::new(1.5, -2.0),
        },
    )
    .unwrap();
    let mut sign_changes = [0; 2];
    let mut last = sim.dq();
    for _ in 0..3000 {
        sim.advance(&V2::zeros(), 1e-3).unwrap();
        for j in 0..2 {
            if sim.dq()[j] * last[j] < 0.0 {
                sign_changes[j] += 1;
            }
        }
        last = sim.dq();
    }
    let rest = sim.state();
    assert_eq!(rest.dq, V2::zeros(), "both joints at rest exactly");
    for _ in 0..1000 {
        sim.advance(&V2::zeros(), 1e-3).unwrap();
    }
    assert_eq!(sim.state(), rest, "and they stay there bit for bit");
    assert!(
        sign_changes.iter().all(|&n| n <= 4),
        "velocity reversals {sign_changes:?}"
    );
    // Friction held it where gravity alone would not: |G| below the level.
    let g = TwoLinkArm::paper().gravity(&rest.q);
    assert!(g[0].abs() <= 8.049 && g[1].abs() <= 1.734, "{g:?}");
    assert!(rest.q.amax() > 0.01, "it slid some way first: {:?}", rest.q);
}

#[test]
fn stopping_point_is_located_exactly() {
    let block = Block { m: 2.0, f: 3.0 };
    // Substeps of 30 ms: RK4 is exact for piecewise-constant acceleration, so the result
    // is only right if the stop inside a substep is located.
    let start = PlantState {
        q: Vector::<1>::zeros(),
        dq: Vector::<1>::new(1.0),
    };
    let mut sim = RobotSim::new(block, start)
        .unwrap()
        .with_substep(0.03)
        .unwrap();
    // 0.5 s with tau = 0: deceleration f/m = 1.5, so v = 0.25 and x = 0.5 - 0.1875.
    sim.advance(&Vector::<1>::new(0.0), 0.5).unwrap();
    assert!((sim.q()[0] - 0.3125).abs() < 1e-12 && (sim.dq()[0] - 0.25).abs() < 1e-12);
    // Then tau = 1.2: deceleration (3 - 1.2)/2 = 0.9, stops after 0.2777... s (inside a
    // substep) at x = 0.3125 + 0.25^2 / 1.8, and sticks there since |1.2| < 3.
    sim.advance(&Vector::<1>::new(1.2), 0.5).unwrap();
    assert!(
        (sim.q()[0] - (0.3125 + 0.0625 / 1.8)).abs() < 1e-12,
        "{}",
        sim.q()[0]
    );
    assert_eq!(sim.dq()[0], 0.0);
}

#[test]
fn the_brake_holds_any_torque_and_releases() {
    let mut sim = ArmSim::from_params(
        ArmParams::paper(),
        PlantState {
            q: V2::new(1.0, 0.5),
            dq: V2::new(0.3, 0.0),
        },
    )
    .unwrap();
    sim.set_brake(true);
    assert_eq!(sim.dq(), V2::zeros());
    sim.advance(&V2::new(100.0, -50.0), 0.5).unwrap();
    assert_eq!(sim.q(), V2::new(1.0, 0.5));
    sim.set_brake(false);
    // Released at q1 = 1 rad the arm falls: G1 = 38.5 sin 1 + ... >> 8 N m.
    sim.advance(&V2::zeros(), 0.1).unwrap();
    assert!(sim.q()[0] < 0.99, "{:?}", sim.q());
    // One joint only.
    let mut sim =
        ArmSim::from_params(ArmParams::paper(), PlantState::at_rest(V2::new(1.0, 0.5))).unwrap();
    sim.set_joint_brake(1, true);
    sim.advance(&V2::zeros(), 0.1).unwrap();
    assert!(sim.q()[0] < 0.99 && sim.q()[1] == 0.5, "{:?}", sim.q());
}

#[test]
fn plants_work_behind_a_trait_object_and_bad_input_is_refused() {
    let arm = TwoLinkArm::paper();
    let dynamic: &dyn Plant<2> = &arm;
    let mut sim = RobotSim::new(dynamic, PlantState::at_rest(V2::new(1.0, 0.0))).unwrap();
    sim.advance(&V2::zeros(), 1e-3).unwrap();
    assert!(sim.q()[0] < 1.0);
    let before = sim.state();
    assert!(sim.advance(&V2::new(f64::NAN, 0.0), 1e-3).is_err());
    assert!(sim.advance(&V2::zeros(), 0.0).is_err());
    assert!(sim.advance(&V2::zeros(), f64::INFINITY).is_err());
    assert_eq!(sim.state(), before);
    assert!(sim
        .set_state(PlantState {
            q: V2::new(f64::NAN, 0.0),
            dq: V2::zeros()
        })
        .is_err());
    let e = ArmSim::from_params(
        ArmParams {
            theta3: -1.0,
            ..ArmParams::paper()
        },
        PlantState::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("[plant] theta3"), "{e}");
}
