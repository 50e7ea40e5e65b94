//! A thread-safe least-recently-used cache bounded by bytes, with hit
//! counters, shared by all environments of a process.

use std::collections::HashMap;
use std::hash::Hash;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

struct Entry<V> {
    value: Arc<V>,
    bytes: usize,
    tick: u64,
}

struct Inner<K, V> {
    map: HashMap<K, Entry<V>>,
    bytes: usize,
    tick: u64,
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
            inner: Mutex::new(Inner { map: HashMap::new(), bytes: 0, tick: 0 }),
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
        g.tick += 1;
        let tick = g.tick;
        match g.map.get_mut(key) {
            Some(e) => {
                e.tick = tick;
                self.hits.fetch_add(1, Ordering::Relaxed);
                Some(e.value.clone())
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
        g.tick += 1;
        let tick = g.tick;
        if let Some(old) = g.map.insert(key, Entry { value, bytes, tick }) {
            g.bytes -= old.bytes;
        }
        g.bytes += bytes;
        while g.bytes > self.capacity {
            // Eviction scans for the oldest entry: O(entries), paid only
            // when the cache is full; entries are large (tens of KB).
            let oldest = g.map.iter().min_by_key(|(_, e)| e.tick).map(|(k, _)| k.clone()).expect("non-empty");
            let e = g.map.remove(&oldest).expect("present");
            g.bytes -= e.bytes;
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
}
