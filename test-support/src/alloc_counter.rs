//! A counting global allocator for test binaries and benchmarks, to prove that a code path
//! (the cycle) does not allocate.
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOC: hil_test_support::alloc_counter::CountingAllocator =
//!     hil_test_support::alloc_counter::CountingAllocator::new();
//!
//! let (_, counts) = hil_test_support::alloc_counter::count_in_this_thread(|| cycle());
//! assert!(counts.is_zero());
//! ```
//! Per-thread counting uses const-initialised thread-local `Cell`s: they need no lazy
//! registration, so the allocator never allocates on its own behalf.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

use serde::{Deserialize, Serialize};

/// Allocation events.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct AllocCounts {
    /// `alloc` and `alloc_zeroed` calls.
    pub allocs: u64,
    /// `dealloc` calls.
    pub deallocs: u64,
    /// `realloc` calls.
    pub reallocs: u64,
    /// Bytes requested by allocs and reallocs (new size).
    pub bytes: u64,
}

impl AllocCounts {
    /// No allocator call at all.
    pub fn is_zero(&self) -> bool {
        *self == AllocCounts::default()
    }

    fn add(self, o: AllocCounts) -> AllocCounts {
        AllocCounts {
            allocs: self.allocs + o.allocs,
            deallocs: self.deallocs + o.deallocs,
            reallocs: self.reallocs + o.reallocs,
            bytes: self.bytes + o.bytes,
        }
    }
}

thread_local! {
    static TRACKING: Cell<bool> = const { Cell::new(false) };
    static COUNTS: Cell<AllocCounts> = const {
        Cell::new(AllocCounts { allocs: 0, deallocs: 0, reallocs: 0, bytes: 0 })
    };
}

#[inline]
fn bump(f: impl FnOnce(&mut AllocCounts)) {
    // try_with: the allocator may run while this thread's locals are being torn down.
    let on = TRACKING.try_with(Cell::get).unwrap_or(false);
    if on {
        let _ = COUNTS.try_with(|c| {
            let mut v = c.get();
            f(&mut v);
            c.set(v);
        });
    }
}

/// `System` plus process-wide atomic counters and opt-in per-thread counters.
#[derive(Debug)]
pub struct CountingAllocator {
    allocs: AtomicU64,
    deallocs: AtomicU64,
    reallocs: AtomicU64,
    bytes: AtomicU64,
}

impl Default for CountingAllocator {
    fn default() -> Self {
        Self::new()
    }
}

impl CountingAllocator {
    /// A fresh allocator, usable in a `static`.
    pub const fn new() -> Self {
        Self {
            allocs: AtomicU64::new(0),
            deallocs: AtomicU64::new(0),
            reallocs: AtomicU64::new(0),
            bytes: AtomicU64::new(0),
        }
    }

    /// Process-wide totals since start.
    pub fn totals(&self) -> AllocCounts {
        AllocCounts {
            allocs: self.allocs.load(Relaxed),
            deallocs: self.deallocs.load(Relaxed),
            reallocs: self.reallocs.load(Relaxed),
            bytes: self.bytes.load(Relaxed),
        }
    }
}

// SAFETY: every call is forwarded unchanged to `System`; counting has no effect on memory.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        self.allocs.fetch_add(1, Relaxed);
        self.bytes.fetch_add(layout.size() as u64, Relaxed);
        bump(|c| {
            c.allocs += 1;
            c.bytes += layout.size() as u64;
        });
        // SAFETY: caller upholds GlobalAlloc::alloc's contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        self.allocs.fetch_add(1, Relaxed);
        self.bytes.fetch_add(layout.size() as u64, Relaxed);
        bump(|c| {
            c.allocs += 1;
            c.bytes += layout.size() as u64;
        });
        // SAFETY: caller upholds GlobalAlloc::alloc_zeroed's contract.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        self.deallocs.fetch_add(1, Relaxed);
        bump(|c| c.deallocs += 1);
        // SAFETY: caller upholds GlobalAlloc::dealloc's contract.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        self.reallocs.fetch_add(1, Relaxed);
        self.bytes.fetch_add(new_size as u64, Relaxed);
        bump(|c| {
            c.reallocs += 1;
            c.bytes += new_size as u64;
        });
        // SAFETY: caller upholds GlobalAlloc::realloc's contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Restores the enclosing scope's tracking state even if `f` panics.
struct Scope {
    was_tracking: bool,
    outer: AllocCounts,
}

impl Drop for Scope {
    fn drop(&mut self) {
        let inner = COUNTS.with(Cell::get);
        // Nested scopes: the outer one also sees what happened inside.
        COUNTS.with(|c| c.set(self.outer.add(inner)));
        TRACKING.with(|t| t.set(self.was_tracking));
    }
}

/// Runs `f` and returns what this thread allocated meanwhile (other threads are not
/// counted). Counts stay zero unless [`CountingAllocator`] is the global allocator; check
/// with [`is_installed`].
pub fn count_in_this_thread<R>(f: impl FnOnce() -> R) -> (R, AllocCounts) {
    let scope = Scope {
        was_tracking: TRACKING.with(Cell::get),
        outer: COUNTS.with(Cell::get),
    };
    COUNTS.with(|c| c.set(AllocCounts::default()));
    TRACKING.with(|t| t.set(true));
    let r = f();
    let counts = COUNTS.with(Cell::get);
    drop(scope);
    (r, counts)
}

/// Whether a [`CountingAllocator`] is this binary's global allocator (so zero counts mean
/// something).
pub fn is_installed() -> bool {
    let (_, c) = count_in_this_thread(|| drop(std::hint::black_box(Box::new(0u64))));
    c.allocs > 0
}
