//! Fingerprint bit vectors and their Tanimoto similarity (mode counting, batch similarity).

/// A fixed-length bit vector fingerprint (bit `i` is bit `i % 64` of block `i / 64`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fingerprint {
    blocks: Vec<u64>,
    n_bits: usize,
}

impl Fingerprint {
    /// Wraps 64-bit blocks; bits at or past `n_bits` must be zero.
    pub(crate) fn from_blocks(blocks: Vec<u64>, n_bits: usize) -> Self {
        debug_assert_eq!(blocks.len(), n_bits.div_ceil(64));
        Fingerprint { blocks, n_bits }
    }

    /// Number of bits (2048 for the RDKit fingerprint).
    pub fn len(&self) -> usize {
        self.n_bits
    }

    pub fn is_empty(&self) -> bool {
        self.n_bits == 0
    }

    pub fn get(&self, bit: usize) -> bool {
        bit < self.n_bits && (self.blocks[bit / 64] >> (bit % 64)) & 1 == 1
    }

    pub fn count_ones(&self) -> u32 {
        self.blocks.iter().map(|b| b.count_ones()).sum()
    }

    /// Indices of the set bits, ascending.
    pub fn on_bits(&self) -> Vec<usize> {
        (0..self.n_bits).filter(|&i| self.get(i)).collect()
    }

    pub fn blocks(&self) -> &[u64] {
        &self.blocks
    }
}

/// Tanimoto similarity |a ∧ b| / |a ∨ b|, as RDKit's `TanimotoSimilarity` (1 when both are empty).
///
/// Fingerprints of different lengths share no meaning; their similarity is 0.
pub fn tanimoto(a: &Fingerprint, b: &Fingerprint) -> f64 {
    if a.n_bits != b.n_bits {
        return 0.0;
    }
    let (common, union) = a
        .blocks
        .iter()
        .zip(&b.blocks)
        .fold((0u32, 0u32), |(c, u), (x, y)| {
            (c + (x & y).count_ones(), u + (x | y).count_ones())
        });
    if union == 0 {
        1.0
    } else {
        f64::from(common) / f64::from(union)
    }
}

/// The mean Tanimoto similarity over all unordered pairs {i, j}, i ≠ j, of a set of fingerprints
/// (2 / (n (n − 1)) Σ_{i<j} T(f_i, f_j)): how alike the molecules of one batch are, the diversity
/// measure beside the mode count. A molecule sampled twice is a pair of similarity 1. None for
/// fewer than two fingerprints.
pub fn mean_pairwise_tanimoto(fingerprints: &[Fingerprint]) -> Option<f64> {
    let n = fingerprints.len();
    if n < 2 {
        return None;
    }
    let sum: f64 = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .map(|(i, j)| tanimoto(&fingerprints[i], &fingerprints[j]))
        .sum();
    Some(sum / (n * (n - 1) / 2) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_pairwise_tanimoto_averages_the_pairs() {
        let a = Fingerprint::from_blocks(vec![0b1011], 64);
        let b = Fingerprint::from_blocks(vec![0b0011], 64);
        let c = Fingerprint::from_blocks(vec![0b0100], 64);
        // T(a, b) = 2/3, T(a, c) = 0, T(b, c) = 0.
        assert_eq!(
            mean_pairwise_tanimoto(&[a.clone(), b.clone(), c]),
            Some(2.0 / 9.0)
        );
        assert_eq!(mean_pairwise_tanimoto(&[a.clone(), a.clone()]), Some(1.0));
        assert_eq!(mean_pairwise_tanimoto(&[a]), None);
        assert_eq!(mean_pairwise_tanimoto(&[]), None);
    }

    #[test]
    fn tanimoto_counts_common_over_union() {
        let a = Fingerprint::from_blocks(vec![0b1011, 0], 128);
        let b = Fingerprint::from_blocks(vec![0b0011, 1], 128);
        // common: bits 0, 1; union: bits 0, 1, 3, 64.
        assert_eq!(tanimoto(&a, &b), 0.5);
        assert_eq!(tanimoto(&a, &a), 1.0);
        let empty = Fingerprint::from_blocks(vec![0, 0], 128);
        assert_eq!(tanimoto(&empty, &empty), 1.0);
        assert_eq!(tanimoto(&a, &empty), 0.0);
        assert_eq!(a.on_bits(), vec![0, 1, 3]);
        assert_eq!(b.count_ones(), 3);
    }
}
