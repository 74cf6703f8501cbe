//! A hasher for integer keys (packet ids, interval lengths in ns) of maps that are only looked
//! up, never iterated, so their order cannot reach an output. SipHash, the standard library's
//! default, costs more than the rest of a lookup for such keys; sequential and regularly spaced
//! integers spread well under Fibonacci hashing (Knuth, TAOCP vol. 3, §6.4: `x · 2^64/φ`).
//!
//! ```
//! use kairos::hash::IntMap;
//! let mut m: IntMap<u64, &str> = IntMap::default();
//! m.insert(7, "seven");
//! assert_eq!(m.get(&7), Some(&"seven"));
//! ```

use std::hash::{BuildHasherDefault, Hasher};

/// Fibonacci hashing of integer keys (any other input is folded in byte by byte).
#[derive(Default, Clone, Copy, Debug)]
pub struct IntHasher(u64);

const PHI64: u64 = 0x9E37_79B9_7F4A_7C15;

impl Hasher for IntHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 = (self.0.rotate_left(8) ^ u64::from(*b)).wrapping_mul(PHI64);
        }
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0 ^ x).wrapping_mul(PHI64);
    }
    fn write_usize(&mut self, x: usize) {
        self.write_u64(x as u64);
    }
}

/// A `HashMap` keyed by integers, hashed by [`IntHasher`] (lookups only: never iterate it
/// where the order could reach an output).
pub type IntMap<K, V> = std::collections::HashMap<K, V, BuildHasherDefault<IntHasher>>;

/// A `HashSet` of integers, hashed by [`IntHasher`].
pub type IntSet<K> = std::collections::HashSet<K, BuildHasherDefault<IntHasher>>;
