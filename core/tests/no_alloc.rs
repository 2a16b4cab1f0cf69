//! The control cycle allocates nothing: a counting global allocator watches `step`, counting
//! on the test's own thread only (the harness's threads allocate whenever they like, which
//! made a process-wide count fail now and then under load).

use ofpid_core::{Regulator, RegulatorConfig, Vector};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCS.with(Cell::get)
}

fn count() {
    let _ = ALLOCS.try_with(|n| n.set(n.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_output_advance_do_not_allocate() {
    let mut reg = Regulator::new(RegulatorConfig::paper()).unwrap();
    let mut q = Vector::<2>::zeros();
    let mut sink = 0.0;
    let mut limited = RegulatorConfig::paper();
    limited.torque_limit = Some(Vector::<2>::new(50.0, 50.0));
    let before = allocations();
    for k in 0..10_000 {
        let tau = reg.step(&q).unwrap();
        sink += tau[0] + reg.output(&q).unwrap()[1];
        reg.advance(&q).unwrap();
        let _ = reg.step(&Vector::<2>::new(f64::NAN, 0.0));
        if k == 5000 {
            reg.set_config(limited).unwrap();
        }
        q[0] += 1e-4;
        q[1] -= 2e-4;
    }
    let after = allocations();
    assert!(sink.is_finite());
    assert_eq!(after - before, 0, "the control cycle allocated");
}
