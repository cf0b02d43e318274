//! The control-rate functions allocate nothing: a counting global allocator proves it.
//! One test in this binary, so no other test thread allocates while it counts.

use scolio_studio::io::sgp_toml::paper_sgp2;
use scolio_studio::io::torso_toml::shipped_torso;
use scolio_studio::model::dynamics::inverse_dynamics;
use scolio_studio::model::integrator::{PlatformState, rk4_step};
use scolio_studio::model::kinematics::{FkOptions, forward_kinematics, inverse_kinematics};
use scolio_studio::model::pose::{Pose, Vec3, Vec6};
use scolio_studio::model::trajectory::{PAPER_Q0, run_a};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_step_allocates_nothing() {
    // Model, torso and trajectory are built (and allocate) once, before counting.
    let sgp = paper_sgp2();
    let rest = Pose::from_xyz_angles(&PAPER_Q0);
    let torso = shipped_torso("six", rest).unwrap();
    let traj = run_a();
    let options = FkOptions::default();
    let mut state = PlatformState {
        pose: rest,
        twist: Default::default(),
    };
    let mut checksum = 0.0;

    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for k in 0..200 {
        let p = traj.sample(k as f64 * 1e-3);
        let fe = torso.wrench(&p.pose, &p.twist, &p.accel);
        let id = inverse_dynamics(&sgp, &p.pose, &p.twist, &p.accel, &fe).unwrap();
        state = rk4_step(&sgp, &torso, &state, &id.tau, &Vec6::zeros(), 1e-3).unwrap();
        let target = p.pose.retract(&Vec3::new(1e-5, 0.0, 0.0), &Vec3::zeros());
        let lengths = inverse_kinematics(&sgp, &target).length;
        let fk = forward_kinematics(&sgp, &lengths, &p.pose, &options).unwrap();
        checksum += id.tau[0] + state.pose.position.x + fk.pose.position.x;
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(checksum.is_finite());
    assert_eq!(after - before, 0, "heap allocations in 200 steps");
    // The counter does count: one boxed value is one allocation.
    let boxed = std::hint::black_box(Box::new(checksum));
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst) - after, 1);
    drop(boxed);
}
