//! The counting allocator, installed for real as this binary's global allocator.

use hil_test_support::alloc_counter::{count_in_this_thread, is_installed, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator::new();

#[test]
fn installed_and_counting() {
    assert!(is_installed());
    let (v, c) = count_in_this_thread(|| {
        let mut v = std::hint::black_box(Vec::with_capacity(1));
        v.push(1u32);
        v.push(2); // grows: one realloc
        std::hint::black_box(v)
    });
    assert_eq!(v.len(), 2);
    assert_eq!(c.allocs, 1);
    assert_eq!(c.reallocs, 1);
    assert_eq!(c.deallocs, 0);
    let (_, c) = count_in_this_thread(|| drop(v));
    assert_eq!(c.deallocs, 1);
    assert!(ALLOC.totals().allocs >= 1);
}

#[test]
fn other_threads_are_not_counted() {
    let (_, c) = count_in_this_thread(|| {
        // The spawn itself allocates here; what the child does must not appear.
        let h = std::thread::spawn(|| {
            let v: Vec<u8> = (0..1000).map(|i| i as u8).collect();
            v.len()
        });
        h.join().unwrap()
    });
    let (_, spawn_only) = count_in_this_thread(|| std::thread::spawn(|| 0usize).join().unwrap());
    assert_eq!(c.allocs, spawn_only.allocs);
}

#[test]
fn nested_scopes_add_up() {
    let (inner, outer) = count_in_this_thread(|| {
        // black_box: the optimiser may otherwise elide unused boxes altogether.
        let b = std::hint::black_box(Box::new(1u8));
        let (_, inner) = count_in_this_thread(|| std::hint::black_box(Box::new(2u8)));
        drop(b);
        inner
    });
    assert_eq!(inner.allocs, 1);
    assert_eq!(outer.allocs, 2);
}

#[test]
fn nothing_counts_outside_a_scope_after_a_panic() {
    let r = std::panic::catch_unwind(|| count_in_this_thread(|| panic!("boom")));
    assert!(r.is_err());
    // Tracking was switched off by the scope guard: a fresh scope starts at zero.
    let (_, c) = count_in_this_thread(|| ());
    assert!(c.is_zero());
}
