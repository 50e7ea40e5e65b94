//! A thread-safe least-recently-used cache bounded by bytes, with hit
//! counters, shared by all environments of a process.

use std::collections::HashMap;
use std::hash::Hash;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// No node: the ends of the recency list.
const NIL: usize = usize::MAX;

/// A held entry, linked into the recency list by node indices.
struct Node<K, V> {
    key: K,
    value: Arc<V>,
    bytes: usize,
    /// The next more recently used node.
    newer: usize,
    /// The next less recently used node.
    older: usize,
}

/// The entries and their recency list: a hit moves its node to the front, an eviction
/// drops the back, both O(1) with no allocation (a full spectrogram cache holds ~15,000
/// entries, and every miss then evicts one).
struct Inner<K, V> {
    map: HashMap<K, usize>,
    nodes: Vec<Node<K, V>>,
    /// Most recently used.
    newest: usize,
    /// Least recently used.
    oldest: usize,
    bytes: usize,
}

impl<K: Hash + Eq + Clone, V> Inner<K, V> {
    fn unlink(&mut self, i: usize) {
        let (newer, older) = (self.nodes[i].newer, self.nodes[i].older);
        self.point_neighbours(newer, older, older, newer);
    }

    /// Points the node `newer` (or `newest`, when NIL) at `newer_gets` as its older
    /// neighbour, and the node `older` (or `oldest`) at `older_gets` as its newer one:
    /// unlinking a node joins its two neighbours; moving one to another index points
    /// both at that index.
    fn point_neighbours(&mut self, newer: usize, older: usize, newer_gets: usize, older_gets: usize) {
        match newer {
            NIL => self.newest = newer_gets,
            n => self.nodes[n].older = newer_gets,
        }
        match older {
            NIL => self.oldest = older_gets,
            o => self.nodes[o].newer = older_gets,
        }
    }

    fn push_newest(&mut self, i: usize) {
        self.nodes[i].newer = NIL;
        self.nodes[i].older = self.newest;
        match self.newest {
            NIL => self.oldest = i,
            n => self.nodes[n].newer = i,
        }
        self.newest = i;
    }

    /// Drops the least recently used entry; the last node moves into its slot.
    fn evict_oldest(&mut self) {
        let i = self.oldest;
        self.unlink(i);
        let gone = self.nodes.swap_remove(i);
        self.map.remove(&gone.key);
        self.bytes -= gone.bytes;
        if i < self.nodes.len() {
            let (newer, older) = (self.nodes[i].newer, self.nodes[i].older);
            self.point_neighbours(newer, older, i, i);
            *self.map.get_mut(&self.nodes[i].key).expect("every node is mapped") = i;
        }
    }
}

/// An LRU cache holding at most `capacity` bytes of values.
pub struct ByteLru<K, V> {
    capacity: usize,
    inner: Mutex<Inner<K, V>>,
    hits: AtomicU64,
    misses: AtomicU64,
}

/// Counters of a cache.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CacheStats {
    /// Lookups that found their value.
    pub hits: u64,
    /// Lookups that did not.
    pub misses: u64,
    /// Entries held.
    pub entries: usize,
    /// Bytes held.
    pub bytes: usize,
}

impl CacheStats {
    /// Hits over lookups (0 when none).
    pub fn hit_rate(&self) -> f64 {
        let n = self.hits + self.misses;
        if n == 0 {
            0.0
        } else {
            self.hits as f64 / n as f64
        }
    }
}

impl<K: Hash + Eq + Clone, V> ByteLru<K, V> {
    /// An empty cache of `capacity` bytes (0 disables caching).
    pub fn new(capacity: usize) -> Self {
        ByteLru {
            capacity,
            inner: Mutex::new(Inner {
                map: HashMap::new(),
                nodes: Vec::new(),
                newest: NIL,
                oldest: NIL,
                bytes: 0,
            }),
            hits: AtomicU64::new(0),
            misses: AtomicU64::new(0),
        }
    }

    /// The bound in bytes (0: nothing is kept).
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The value for `key`, if held (marks it recently used).
    pub fn get(&self, key: &K) -> Option<Arc<V>> {
        let mut g = self.inner.lock().expect("cache lock");
        match g.map.get(key).copied() {
            Some(i) => {
                g.unlink(i);
                g.push_newest(i);
                self.hits.fetch_add(1, Ordering::Relaxed);
                Some(g.nodes[i].value.clone())
            }
            None => {
                self.misses.fetch_add(1, Ordering::Relaxed);
                None
            }
        }
    }

    /// Stores `value` of `bytes` bytes, evicting least recently used
    /// entries to stay within capacity.
    pub fn insert(&self, key: K, value: Arc<V>, bytes: usize) {
        if bytes > self.capacity {
            return;
        }
        let mut g = self.inner.lock().expect("cache lock");
        let i = match g.map.get(&key).copied() {
            Some(i) => {
                let old = std::mem::replace(&mut g.nodes[i].bytes, bytes);
                g.nodes[i].value = value;
                g.bytes -= old;
                g.unlink(i);
                i
            }
            None => {
                let i = g.nodes.len();
                g.nodes.push(Node { key: key.clone(), value, bytes, newer: NIL, older: NIL });
                g.map.insert(key, i);
                i
            }
        };
        g.push_newest(i);
        g.bytes += bytes;
        // The new entry is the newest and fits alone, so it is never the one dropped.
        while g.bytes > self.capacity {
            g.evict_oldest();
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> CacheStats {
        let g = self.inner.lock().expect("cache lock");
        CacheStats {
            hits: self.hits.load(Ordering::Relaxed),
            misses: self.misses.load(Ordering::Relaxed),
            entries: g.map.len(),
            bytes: g.bytes,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evicts_least_recently_used_within_the_byte_bound() {
        let c = ByteLru::new(30);
        c.insert(1, Arc::new("a"), 10);
        c.insert(2, Arc::new("b"), 10);
        c.insert(3, Arc::new("c"), 10);
        assert!(c.get(&1).is_some()); // 1 is now the most recent.
        c.insert(4, Arc::new("d"), 10); // evicts 2
        assert!(c.get(&2).is_none());
        assert!(c.get(&3).is_some() && c.get(&4).is_some() && c.get(&1).is_some());
        let s = c.stats();
        assert_eq!((s.entries, s.bytes, s.hits, s.misses), (3, 30, 4, 1));
        assert!((s.hit_rate() - 0.8).abs() < 1e-12);
        c.insert(5, Arc::new("huge"), 31); // larger than the cache: not kept
        assert!(c.get(&5).is_none());
    }

    /// The definition: entries in order of last use, the oldest dropped while over the bound.
    #[derive(Default)]
    struct Model {
        by_use: Vec<(u8, u32, usize)>,
    }

    impl Model {
        fn get(&mut self, k: u8) -> Option<u32> {
            let i = self.by_use.iter().position(|e| e.0 == k)?;
            let e = self.by_use.remove(i);
            self.by_use.push(e);
            Some(e.1)
        }

        fn insert(&mut self, k: u8, v: u32, bytes: usize, capacity: usize) {
            if bytes > capacity {
                return;
            }
            self.by_use.retain(|e| e.0 != k);
            self.by_use.push((k, v, bytes));
            while self.by_use.iter().map(|e| e.2).sum::<usize>() > capacity {
                self.by_use.remove(0);
            }
        }
    }

    proptest::proptest! {
        #[test]
        fn behaves_as_the_definition(
            capacity in 0usize..60,
            ops in proptest::collection::vec((proptest::bool::ANY, 0u8..12, 1usize..25), 1..200),
        ) {
            let c = ByteLru::new(capacity);
            let mut m = Model::default();
            for (i, &(is_get, k, bytes)) in ops.iter().enumerate() {
                if is_get {
                    proptest::prop_assert_eq!(c.get(&k).map(|v| *v), m.get(k));
                } else {
                    c.insert(k, Arc::new(i as u32), bytes);
                    m.insert(k, i as u32, bytes, capacity);
                }
                let s = c.stats();
                proptest::prop_assert_eq!(s.entries, m.by_use.len());
                proptest::prop_assert_eq!(s.bytes, m.by_use.iter().map(|e| e.2).sum::<usize>());
            }
        }
    }
}
