//! A global allocator for a process with a real-time thread.
//!
//! The controller's own code allocates nothing in the loop, but iceoryx2 0.10 heap-allocates a
//! small shared state (48 bytes) for every sample it loans, so each publish would call `malloc`.
//! [`RtPool`] serves the allocations of up to [`BLOCK`] bytes that a thread makes between
//! [`enter`] and [`leave`] from a fixed pool of blocks (a lock-free stack over a static array:
//! O(1), no lock, no system call); everything else goes to the system allocator. A block freed by
//! any thread returns to the pool. The counts of what a real-time thread took from the pool and
//! from the system are kept per thread ([`counts`]), so the loop can report that it never reached
//! the system allocator.
//!
//! Install it in the binary: `#[global_allocator] static A: RtPool = RtPool;`. Without it,
//! [`enter`] and [`leave`] only set a flag.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::{Cell, UnsafeCell};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

/// Largest allocation (bytes, and alignment) served from the pool.
pub const BLOCK: usize = 64;
/// Blocks in the pool (256 KiB).
pub const BLOCKS: usize = 4096;

#[repr(C, align(64))]
struct Block(UnsafeCell<[u8; BLOCK]>);

struct Pool([Block; BLOCKS]);

// SAFETY: a block is handed to one owner at a time by the free stack; the pool itself is never
// accessed except through those exclusively owned blocks.
#[allow(unsafe_code)]
unsafe impl Sync for Pool {}

static POOL: Pool = Pool([const { Block(UnsafeCell::new([0; BLOCK])) }; BLOCKS]);
/// The free stack of block indices: lock-free, with a tag against ABA. The allocator uses one
/// static instance ([`FREE`]); tests make their own.
struct FreeStack {
    /// Links: index + 1 of the next free block (0: none).
    next: [AtomicU32; BLOCKS],
    /// Head: (tag << 32) | (index + 1).
    head: AtomicU64,
    /// Blocks never used yet are handed out from here before the stack has any.
    fresh: AtomicU32,
}

static FREE: FreeStack = FreeStack::new();

thread_local! {
    static REAL_TIME: Cell<bool> = const { Cell::new(false) };
    static FROM_POOL: Cell<u64> = const { Cell::new(0) };
    static FROM_SYSTEM: Cell<u64> = const { Cell::new(0) };
}

/// From now on the calling thread's small allocations come from the pool (when [`RtPool`] is
/// the global allocator), and its allocations are counted.
pub fn enter() {
    REAL_TIME.with(|r| r.set(true));
}

/// The calling thread allocates from the system again.
pub fn leave() {
    REAL_TIME.with(|r| r.set(false));
}

/// What the calling thread allocated while in real-time mode: (from the pool, from the system).
pub fn counts() -> (u64, u64) {
    (FROM_POOL.with(|n| n.get()), FROM_SYSTEM.with(|n| n.get()))
}

fn base() -> usize {
    POOL.0.as_ptr() as usize
}

impl FreeStack {
    const fn new() -> Self {
        Self { next: [const { AtomicU32::new(0) }; BLOCKS], head: AtomicU64::new(0), fresh: AtomicU32::new(0) }
    }

    fn pop(&self) -> Option<usize> {
        let mut h = self.head.load(Ordering::Acquire);
        loop {
            let top = (h & 0xffff_ffff) as usize;
            if top == 0 {
                break;
            }
            let next = u64::from(self.next[top - 1].load(Ordering::Relaxed));
            let new = (((h >> 32).wrapping_add(1)) << 32) | next;
            match self.head.compare_exchange_weak(h, new, Ordering::AcqRel, Ordering::Acquire) {
                Ok(_) => return Some(top - 1),
                Err(now) => h = now,
            }
        }
        let fresh = self.fresh.fetch_add(1, Ordering::Relaxed) as usize;
        if fresh < BLOCKS {
            Some(fresh)
        } else {
            self.fresh.store(BLOCKS as u32, Ordering::Relaxed); // no wrap-around, however many misses
            None
        }
    }

    fn push(&self, i: usize) {
        let mut h = self.head.load(Ordering::Acquire);
        loop {
            self.next[i].store((h & 0xffff_ffff) as u32, Ordering::Relaxed);
            let new = (((h >> 32).wrapping_add(1)) << 32) | (i as u64 + 1);
            match self.head.compare_exchange_weak(h, new, Ordering::AcqRel, Ordering::Acquire) {
                Ok(_) => return,
                Err(now) => h = now,
            }
        }
    }
}

/// The allocator. See the module docs.
#[derive(Debug, Clone, Copy, Default)]
pub struct RtPool;

// SAFETY: pool blocks are BLOCK-sized, BLOCK-aligned, exclusively owned between pop and push,
// and only handed out for layouts that fit them; everything else is the system allocator's,
// forwarded unchanged. `dealloc` tells the two apart by address.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for RtPool {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // `try_with`: the flag may be asked for while the thread's locals are torn down.
        if REAL_TIME.try_with(|r| r.get()).unwrap_or(false) {
            if layout.size() <= BLOCK
                && layout.align() <= BLOCK
                && let Some(i) = FREE.pop()
            {
                let _ = FROM_POOL.try_with(|n| n.set(n.get() + 1));
                return POOL.0[i].0.get().cast();
            }
            let _ = FROM_SYSTEM.try_with(|n| n.set(n.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        let p = ptr as usize;
        if p >= base() && p < base() + BLOCKS * BLOCK {
            FREE.push((p - base()) / BLOCK);
        } else {
            // SAFETY: not a pool block, so the system allocator's, with the caller's contract.
            unsafe { System.dealloc(ptr, layout) }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_are_distinct_aligned_and_come_back() {
        // A stack of its own: the process's allocator (and the other tests) never touch it.
        let stack = Box::new(FreeStack::new());
        let (pop, push) = (|| stack.pop(), |i| stack.push(i));
        let mut seen = std::collections::HashSet::new();
        let taken: Vec<usize> = (0..100).map(|_| pop().unwrap()).collect();
        for &i in &taken {
            assert!(seen.insert(i), "block {i} handed out twice");
            let p = POOL.0[i].0.get() as usize;
            assert_eq!(p % BLOCK, 0);
            assert!(p >= base() && p < base() + BLOCKS * BLOCK);
        }
        for &i in &taken {
            push(i);
        }
        // Freed blocks are reused before fresh ones.
        let again: Vec<usize> = (0..100).map(|_| pop().unwrap()).collect();
        let mut a = again.clone();
        let mut t = taken.clone();
        a.sort_unstable();
        t.sort_unstable();
        assert_eq!(a, t);
        for i in again {
            push(i);
        }
    }

    #[test]
    fn many_threads_take_and_give_back_without_sharing_a_block() {
        let owners: &'static [AtomicU32; BLOCKS] = Box::leak(Box::new([const { AtomicU32::new(0) }; BLOCKS]));
        let stack: &'static FreeStack = Box::leak(Box::new(FreeStack::new()));
        let threads: Vec<_> = (1..=4u32)
            .map(|id| {
                std::thread::spawn(move || {
                    let mut mine = Vec::with_capacity(64);
                    for round in 0..20_000 {
                        if mine.len() < 32 || round % 3 == 0 {
                            if let Some(i) = stack.pop() {
                                assert_eq!(owners[i].swap(id, Ordering::AcqRel), 0, "block {i} owned twice");
                                mine.push(i);
                            }
                        } else if let Some(i) = mine.pop() {
                            assert_eq!(owners[i].swap(0, Ordering::AcqRel), id);
                            stack.push(i);
                        }
                    }
                    for i in mine {
                        owners[i].store(0, Ordering::Release);
                        stack.push(i);
                    }
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
    }
}
