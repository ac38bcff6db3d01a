//! A solve never touches the heap: count allocations with a global
//! allocator wrapping the system one.

// Per-joint loops index several arrays at once.
#![allow(clippy::needless_range_loop)]

mod mpc_support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use controller::mpc::{MpcParams, SolverSettings, solve};
use mpc_support::*;

struct Counting;

thread_local! {
    // Per thread, so that the test harness's own threads do not count.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

fn counting() -> bool {
    // `try_with`: during thread teardown the flag may be gone already.
    COUNTING.try_with(Cell::get).unwrap_or(false)
}

// SAFETY: forwards every call unchanged to `System`.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn solving_does_not_allocate() {
    let robot = robot();
    let table = room_table();
    let mut ws = workspace();
    let settings = SolverSettings::default();
    let mut results = Vec::with_capacity(64);
    for params in [MpcParams::baseline(), MpcParams::paper_tuned()] {
        let problem = problem(&robot, &table, params);
        let mut input = at_rest([3.0, 0.0, 0.0], [0.25, 0.05, 0.1]);
        COUNTING.set(true);
        for _ in 0..30 {
            let result = solve(&problem, &input, &settings, &mut *ws);
            if let Ok((u, _)) = result {
                apply_command(&mut input, &robot, u);
            }
            results.push(result.is_ok());
        }
        // Errors must not allocate either.
        let mut bad = input;
        bad.q[0] = f64::NAN;
        results.push(solve(&problem, &bad, &settings, &mut *ws).is_err());
        COUNTING.set(false);
    }
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 0);
    assert!(results.iter().all(|ok| *ok));
}
