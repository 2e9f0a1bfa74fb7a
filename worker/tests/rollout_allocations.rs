//! A warm rollout engine allocates nothing per batch: its `mjData` and buffers live in
//! its pool (the batch is read in place). Counted with a counting global allocator, in
//! a test binary of its own.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use pgcem_protocol::Batch;
use pgcem_worker::assets::ObjectSpec;
use pgcem_worker::policy::Prior;
use pgcem_worker::rollout::RolloutEngine;
use pgcem_worker::task::push::params::{CostParams, Workspace};
use pgcem_worker::task::push::{scripted, PushModel, ACTION_DIM};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is passed on to the system allocator unchanged; the counter is atomic.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract, which `System` shares.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout (through `alloc` above).
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// A prior whose mean follows the observation, without allocating.
struct Follow;

impl Prior for Follow {
    fn obs_dim(&self) -> usize {
        48
    }
    fn action_dim(&self) -> usize {
        ACTION_DIM
    }
    fn eval_batch(&self, obs: &[f32], batch: usize, mean: &mut [f32], inv_var: &mut [f32]) {
        for r in 0..batch {
            for k in 0..ACTION_DIM {
                mean[r * ACTION_DIM + k] = (0.5 * obs[r * 48 + 16 + k]).tanh();
                inv_var[r * ACTION_DIM + k] = 2.0;
            }
        }
    }
    fn checksum(&self) -> u64 {
        4
    }
}

#[test]
fn a_warm_engine_allocates_nothing_per_batch() {
    let pm = Arc::new(PushModel::load(&ObjectSpec::Prism).unwrap());
    let x0 = scripted::pushing_state(pm.clone());
    let (n, horizon) = (12, 6);
    let controls: Vec<f32> = (0..n * horizon * ACTION_DIM).map(|k| 0.3 * ((k as f32) * 0.61).sin()).collect();
    let cost = CostParams {
        w_pos: 10.0,
        w_grip: 5.0,
        w_ori: 1.0,
        terminal_weight: 1.0,
        approach_offset: 0.1,
        workspace: Workspace { x_min: 0.3, x_max: 0.75, y_min: -0.5, y_max: 0.7 },
    };
    let raw = Batch {
        x0: &x0,
        samples: &controls,
        n_samples: n,
        horizon,
        action_dim: ACTION_DIM,
        task_params: cost.encode(),
        kl_weight: 0.01,
        value_weight: 0.0,
        value_adds: false,
        ..Batch::EMPTY
    };
    let residual = Batch { residual: true, ..raw };
    let engine = RolloutEngine::new(1).unwrap();
    let mut out = Vec::new();
    for (batch, prior) in [(raw, None), (residual, Some(&Follow as &dyn Prior))] {
        engine.rollout(&*pm, &batch, prior, &mut out).unwrap(); // warm-up
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        engine.rollout(&*pm, &batch, prior, &mut out).unwrap();
        let during = ALLOCATIONS.load(Ordering::Relaxed) - before;
        assert_eq!(during, 0, "a warm batch allocated {during} times (prior: {})", prior.is_some());
        assert!(out.iter().all(|o| o.cost.is_finite()));
    }
}
