//! The static memory plan: intermediates (and kernel scratch) whose lifetimes
//! do not overlap share one buffer.
//!
//! Greedy by size (as in TFLite's arena planner): take the items largest
//! first, put each in the first buffer none of whose items is alive at the same
//! time, else open a new buffer. A buffer is as large as its largest item, which
//! is its first. Deterministic: ties break by first use, then by item order.

/// Something the plan places: `bytes` alive from step `first` to `last` inclusive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lifetime {
    pub bytes: u64,
    pub first: usize,
    pub last: usize,
}

#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MemoryPlan {
    /// For each item (in the order given), the shared buffer it lives in.
    pub slot_of: Vec<usize>,
    /// Size of each shared buffer in bytes.
    pub slot_bytes: Vec<u64>,
    /// What the items would take with one buffer each.
    pub unshared_bytes: u64,
}

impl MemoryPlan {
    pub fn new(items: &[Lifetime]) -> MemoryPlan {
        let mut order: Vec<usize> = (0..items.len()).collect();
        order.sort_by_key(|&i| (std::cmp::Reverse(items[i].bytes), items[i].first, i));
        let mut slot_of = vec![0; items.len()];
        let mut slot_bytes: Vec<u64> = Vec::new();
        let mut slot_items: Vec<Vec<usize>> = Vec::new();
        for &i in &order {
            let it = items[i];
            let overlaps = |j: &usize| items[*j].first <= it.last && it.first <= items[*j].last;
            let slot = match slot_items.iter().position(|members| !members.iter().any(overlaps)) {
                Some(s) => s,
                None => {
                    slot_items.push(Vec::new());
                    slot_bytes.push(it.bytes);
                    slot_items.len() - 1
                }
            };
            slot_items[slot].push(i);
            slot_of[i] = slot;
        }
        MemoryPlan { slot_of, slot_bytes, unshared_bytes: items.iter().map(|i| i.bytes).sum() }
    }

    /// Bytes of all shared buffers together.
    pub fn planned_bytes(&self) -> u64 {
        self.slot_bytes.iter().sum()
    }
}
