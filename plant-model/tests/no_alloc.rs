//! A closed-loop sample (sensor, regulator, actuator with delay, robot with stiction events;
//! the default adaptive integrator, its step cap, error bound and interrupt flag) and a bare `RobotSim::advance` (fixed RK4 and adaptive)
//! allocate nothing: checked with a counting global allocator
//! (this test binary only), counting on the test's own thread so that the harness's threads
//! cannot disturb the count.

use ofpid_core::RegulatorConfig;
use ofpid_plant::{
    ActuatorConfig, ArmParams, ClosedLoop, Integrator, IntegratorKind, PlantState, RobotSim,
    SensorConfig, SimSettings, TwoLinkArm, Vector,
};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// An interrupt flag nobody sets.
static NEVER_SET: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

#[test]
fn closed_loop_steps_do_not_allocate() {
    let actuator = ActuatorConfig {
        torque_step: Some(Vector::<2>::new(0.1, 0.01)),
        torque_limit: None,
        delay_samples: 1,
        torque_half_step: false,
    };
    let sensor = SensorConfig {
        noise: 0.01,
        counts_per_rev: Some(4096.0),
        ..Default::default()
    };
    let mut cl = ClosedLoop::from_config(
        &RegulatorConfig::paper(),
        TwoLinkArm::paper(),
        &sensor,
        &actuator,
        &SimSettings::default(),
    )
    .unwrap()
    // polled before every integrator step: still no allocation
    .with_interrupt(&NEVER_SET);
    let mut robot = RobotSim::new(
        TwoLinkArm::new(ArmParams::paper()).unwrap(),
        PlantState::default(),
    )
    .unwrap();
    assert_eq!(
        SimSettings::<2>::default().integrator,
        IntegratorKind::Adaptive
    );
    let mut adaptive = robot
        .clone()
        .with_integrator(Integrator::Adaptive { tolerance: 1e-12 })
        .unwrap();
    let before = allocations();
    // 1.5 s: the transient, joints coming to rest and sticking (events), noise.
    for _ in 0..1500 {
        cl.step().unwrap();
    }
    robot.set_brake(true);
    robot.advance(&Vector::<2>::new(50.0, 5.0), 1e-3).unwrap();
    robot.set_brake(false);
    robot.advance(&Vector::<2>::new(50.0, 5.0), 1e-3).unwrap();
    // long adaptive steps, and a reversal (a stop located inside a step)
    adaptive.advance(&Vector::<2>::new(50.0, 5.0), 0.2).unwrap();
    adaptive
        .advance(&Vector::<2>::new(-50.0, -5.0), 0.2)
        .unwrap();
    assert_eq!(allocations() - before, 0);
    assert!(cl.robot().q()[0] > 0.5, "the loop really ran");
}

#[test]
fn urdf_plant_evaluations_and_steps_do_not_allocate() {
    use ofpid_plant::{ChainSpec, Plant, UrdfChain, UrdfPlant};
    let path = format!("{}/data/spatial4.urdf", env!("CARGO_MANIFEST_DIR"));
    let chain = UrdfChain::from_file(path, &ChainSpec::default()).unwrap();
    let plant = UrdfPlant::<4>::new(&chain).unwrap();
    let mut sim = RobotSim::new(
        plant.clone(),
        PlantState {
            q: Vector::<4>::new(0.3, -0.5, 1.0, 0.2),
            dq: Vector::<4>::new(1.0, 0.0, 2.0, -1.5),
        },
    )
    .unwrap()
    .with_integrator(Integrator::Adaptive { tolerance: 1e-10 })
    .unwrap();
    let (q, dq) = (
        Vector::<4>::new(0.1, 0.2, -0.3, 0.4),
        Vector::<4>::new(-1.0, 0.5, 0.25, 2.0),
    );
    let before = allocations();
    let (m, bias) = plant.mass_and_bias(&q, &dq);
    let c = plant.coriolis_matrix(&q, &dq);
    let g = plant.gravity(&q);
    let u = plant.potential_energy(&q);
    // with Coulomb friction: the joint at rest sticks or breaks away (mode selection)
    for _ in 0..100 {
        sim.advance(&Vector::<4>::new(5.0, -2.0, 0.5, 0.1), 1e-3)
            .unwrap();
    }
    assert_eq!(allocations() - before, 0);
    assert!(m[(0, 0)] > 0.0 && bias.norm() > 0.0 && c.norm() > 0.0 && g.norm() > 0.0);
    assert!(u.is_finite() && sim.q() != Vector::<4>::new(0.3, -0.5, 1.0, 0.2));
}
