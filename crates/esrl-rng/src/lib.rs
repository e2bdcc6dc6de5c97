//! Seeded random streams: Xoshiro256++ with SplitMix64 seeding, and stream derivation; and
//! the FNV-1a content hash that names files by their bytes.
//!
//! There is no global RNG in esrl. Every consumer of randomness (network init, environment
//! noise, exploration, replay sampling, evaluation runs) gets its own stream derived from the
//! user's seed, a [`Purpose`] tag and up to two indices (e.g. region and run). Streams are
//! therefore independent of the order in which threads execute, which is what makes results
//! bit-identical for any thread count. The sampling helpers are our own (not `rand`'s) so the
//! numbers can never change under a dependency upgrade.

/// What a random stream is used for; part of the stream's derivation key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u64)]
pub enum Purpose {
    /// Initial weights of networks.
    NetworkInit = 1,
    /// Environment dynamics (noise, obstacle moves) during training.
    Environment = 2,
    /// Start states of training episodes.
    Starts = 3,
    /// Exploration (ε-greedy coin flips and random actions, A2C action sampling).
    Exploration = 4,
    /// Replay-buffer sampling.
    Replay = 5,
    /// Statistical checking runs.
    Evaluation = 6,
    /// Anything else (tests, benchmarks).
    Other = 7,
}

/// SplitMix64 step: the standard seeding generator for the xoshiro family.
#[inline]
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Xoshiro256++ (Blackman and Vigna), the generator behind every stream in esrl.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// A generator from its raw 256-bit state (must not be all zero).
    pub fn from_state(s: [u64; 4]) -> Self {
        assert!(s != [0; 4], "xoshiro state must not be all zero");
        Rng { s }
    }

    /// The raw state, for checkpoints.
    pub fn state(&self) -> [u64; 4] {
        self.s
    }

    /// A generator seeded from one `u64` through SplitMix64.
    pub fn seed_from_u64(seed: u64) -> Self {
        let mut sm = seed;
        let s = [splitmix64(&mut sm), splitmix64(&mut sm), splitmix64(&mut sm), splitmix64(&mut sm)];
        Rng { s }
    }

    /// The stream for `purpose` and the indices `(a, b)` under the user's `seed`.
    pub fn stream(seed: u64, purpose: Purpose, a: u64, b: u64) -> Self {
        let mut h = seed;
        let mut key = splitmix64(&mut h);
        for part in [purpose as u64, a, b] {
            let mut k = key ^ part.wrapping_mul(0xD6E8_FEB8_6659_FD93);
            key = splitmix64(&mut k);
        }
        Rng::seed_from_u64(key)
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [0, 1) as f32 with 24 random bits.
    #[inline]
    pub fn uniform_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u32 << 24) as f32)
    }

    /// Uniform integer in `0..n` (Lemire's unbiased multiply-and-reject). `n` must be > 0.
    #[inline]
    pub fn below(&mut self, n: u64) -> u64 {
        debug_assert!(n > 0);
        let mut m = (self.next_u64() as u128) * (n as u128);
        if (m as u64) < n {
            let threshold = n.wrapping_neg() % n;
            while (m as u64) < threshold {
                m = (self.next_u64() as u128) * (n as u128);
            }
        }
        (m >> 64) as u64
    }

    /// Uniform index in `0..n` as `usize`.
    #[inline]
    pub fn index(&mut self, n: usize) -> usize {
        self.below(n as u64) as usize
    }

    /// Standard normal sample (Box–Muller, one of the pair).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// 64-bit FNV-1a: a content fingerprint (not a security measure).
#[derive(Clone, Copy, Debug)]
pub struct Fnv(pub u64);

impl Default for Fnv {
    fn default() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    /// Mixes `bytes` in.
    pub fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }

    /// The hash of one byte string.
    pub fn hash(bytes: &[u8]) -> u64 {
        let mut h = Fnv::default();
        h.write(bytes);
        h.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xoshiro_matches_reference_outputs() {
        // Reference xoshiro256++ from state [1, 2, 3, 4]: first output rotl(1 + 4, 23) + 1,
        // second worked by hand from the published update rule.
        let mut r = Rng::from_state([1, 2, 3, 4]);
        assert_eq!(r.next_u64(), 41_943_041);
        assert_eq!(r.next_u64(), 58_720_359);
    }

    #[test]
    fn splitmix_matches_reference() {
        // SplitMix64 from state 1234567: published first output.
        let mut s = 1_234_567u64;
        assert_eq!(splitmix64(&mut s), 6_457_827_717_110_365_317);
    }

    #[test]
    fn below_is_uniform_and_in_range() {
        let mut r = Rng::seed_from_u64(7);
        let mut counts = [0u32; 6];
        for _ in 0..60_000 {
            counts[r.index(6)] += 1;
        }
        for c in counts {
            // 10,000 expected, sd about 91: 5 sd tolerance.
            assert!((c as i64 - 10_000).abs() < 460, "{counts:?}");
        }
    }

    #[test]
    fn streams_differ_by_purpose_and_index() {
        let a = Rng::stream(1, Purpose::Environment, 0, 0).next_u64();
        let b = Rng::stream(1, Purpose::Exploration, 0, 0).next_u64();
        let c = Rng::stream(1, Purpose::Environment, 1, 0).next_u64();
        let d = Rng::stream(1, Purpose::Environment, 0, 1).next_u64();
        let a2 = Rng::stream(1, Purpose::Environment, 0, 0).next_u64();
        assert_eq!(a, a2);
        assert!(a != b && a != c && a != d && c != d);
    }

    #[test]
    fn uniform_in_unit_interval_with_right_mean() {
        let mut r = Rng::seed_from_u64(3);
        let n = 100_000;
        let mut sum = 0.0;
        for _ in 0..n {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            sum += u;
        }
        assert!((sum / n as f64 - 0.5).abs() < 0.005);
    }
}
