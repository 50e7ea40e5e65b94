//! `Policy::act` allocates nothing once its buffers have grown to the batch
//! (issue #4): a global allocator that counts the allocations of the calling
//! thread watches warm calls of every MAST variant at the default size and of
//! AV-Nav.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use mastavn_model::avnav::{AvNav, AvNavConfig};
use mastavn_model::mast::{Mast, MastConfig, Variant};
use mastavn_model::{ActOut, ObsSpec, Policy, StepObs};

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: no panic while the thread's locals are being torn down.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> u64 {
    let before = ALLOCATIONS.with(Cell::get);
    f();
    ALLOCATIONS.with(Cell::get) - before
}

#[test]
fn warm_act_calls_do_not_allocate() {
    let spec = ObsSpec { depth_rows: 64, depth_cols: 64, audio: [65, 26, 2] };
    for variant in [Variant::Full, Variant::NoEncoder, Variant::NoDecoder] {
        for full_attention in [false, true] {
            let cfg = MastConfig { variant, full_attention, ..MastConfig::default() };
            let p = Mast::new(cfg, spec, 2).unwrap();
            let envs = 3;
            let bn = envs * 2;
            let depth: Vec<f32> = (0..bn * spec.depth_len()).map(|i| (i % 17) as f32 / 17.0).collect();
            let audio: Vec<f32> = (0..bn * spec.audio_len()).map(|i| (i % 23) as f32 / 23.0).collect();
            let obs = StepObs { envs, depth: &depth, audio: &audio };
            let mut state = vec![0.0; bn * p.state_len()];
            let mut out = ActOut::default();
            let first = allocations_during(|| p.act(&obs, &mut state, &mut out).unwrap());
            assert!(first > 0, "the counter sees the first call's buffers");
            for call in 0..3 {
                let n = allocations_during(|| p.act(&obs, &mut state, &mut out).unwrap());
                assert_eq!(
                    n, 0,
                    "{variant:?}, full attention {full_attention}: call {call} allocated {n} times"
                );
            }
            let tape = allocations_during(|| p.act_on_tape(&obs, &mut state, &mut out).unwrap());
            assert!(tape > 50, "the tape forward allocates every intermediate ({tape})");
        }
    }
}

#[test]
fn warm_avnav_act_calls_do_not_allocate() {
    let spec = ObsSpec { depth_rows: 64, depth_cols: 64, audio: [65, 26, 2] };
    let p = AvNav::new(AvNavConfig { hidden: 32, seed: 0 }, spec, 2).unwrap();
    let (envs, bn) = (2, 4);
    let depth: Vec<f32> = (0..bn * spec.depth_len()).map(|i| (i % 17) as f32 / 17.0).collect();
    let audio: Vec<f32> = (0..bn * spec.audio_len()).map(|i| (i % 23) as f32 / 23.0).collect();
    let obs = StepObs { envs, depth: &depth, audio: &audio };
    let mut state = vec![0.0; bn * p.state_len()];
    let mut out = ActOut::default();
    assert!(allocations_during(|| p.act(&obs, &mut state, &mut out).unwrap()) > 0);
    for call in 0..3 {
        let n = allocations_during(|| p.act(&obs, &mut state, &mut out).unwrap());
        assert_eq!(n, 0, "call {call} allocated {n} times");
    }
}
