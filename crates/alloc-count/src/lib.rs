//! A counting global allocator for tests that assert that a hot path allocates nothing.
//!
//! [`Counting`] forwards every call unchanged to the system allocator and counts the
//! allocations and reallocations (not the frees) **of the calling thread**; [`allocations`]
//! returns how many `f` made. The counter is per thread, so a measurement never counts
//! another thread that happens to allocate meanwhile (the test harness, a thread pool's
//! worker starting up): run what is measured on the measuring thread (inside a one-thread
//! rayon pool, measure on its worker, where all of its work runs).
//!
//! A test binary installs it once, at its root:
//!
//! ```
//! #[global_allocator]
//! static GLOBAL: alloc_count::Counting = alloc_count::Counting;
//!
//! fn main() {
//!     let mut v = Vec::with_capacity(8);
//!     assert_eq!(alloc_count::allocations(|| v.push(1.0)), 0);
//!     assert_eq!(alloc_count::allocations(|| drop(vec![0u8; 64])), 1);
//! }
//! ```

// The one place of the workspace with `unsafe`: implementing `GlobalAlloc` is unsafe.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    // Const-initialised and without a destructor: reading it never allocates.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

#[inline]
fn count() {
    // `try_with`: a thread being torn down may allocate after its locals are gone.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

/// A pass-through to [`System`] that counts the calling thread's allocations and
/// reallocations.
#[derive(Debug, Clone, Copy, Default)]
pub struct Counting;

// SAFETY: every method forwards its arguments unchanged to `System`, which upholds the
// `GlobalAlloc` contract; the only addition is a thread-local increment, which does not
// allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded contract of `GlobalAlloc::alloc`.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded contract of `GlobalAlloc::alloc_zeroed`.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded contract of `GlobalAlloc::realloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded contract of `GlobalAlloc::dealloc`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations (including reallocations) that `f` makes on the calling thread; zero
/// unless [`Counting`] is the global allocator.
pub fn allocations(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.with(Cell::get);
    f();
    ALLOCATIONS.with(Cell::get) - before
}
