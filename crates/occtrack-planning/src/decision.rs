//! Layout of a planner's decision vector (docs/MODEL.md §4): m control blocks, each holding
//! the 3D velocity controls of the n quadrotors, block-major,
//!
//! ```text
//! z = [u_1(block 0), …, u_n(block 0), u_1(block 1), …, u_n(block m−1)],   dim z = 3·n·m,
//! ```
//!
//! and block j is held for b steps (look-ahead step k uses block ⌊k / b⌋). The offsets are
//! computed here and nowhere else, as [`occtrack_core::model::StateLayout`] does for the state.

use nalgebra::Vector3;

/// Index helpers for the decision vector of `n` quadrotors, `blocks` control blocks each held
/// `block_steps` steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecisionLayout {
    n: usize,
    blocks: usize,
    block_steps: usize,
}

impl DecisionLayout {
    /// The layout of `blocks` blocks of `n` quadrotors' controls, each held `block_steps`
    /// steps (at least 1).
    pub fn new(n: usize, blocks: usize, block_steps: usize) -> Self {
        Self { n, blocks, block_steps: block_steps.max(1) }
    }

    /// Number of quadrotors n.
    pub fn quadrotors(&self) -> usize {
        self.n
    }

    /// Number of control blocks m.
    pub fn blocks(&self) -> usize {
        self.blocks
    }

    /// Steps each block is held (b).
    pub fn block_steps(&self) -> usize {
        self.block_steps
    }

    /// Look-ahead steps m·b.
    pub fn lookahead(&self) -> usize {
        self.blocks * self.block_steps
    }

    /// Number of decision variables 3·n·m.
    pub fn dim(&self) -> usize {
        3 * self.n * self.blocks
    }

    /// The block that look-ahead step `k` applies.
    pub fn block_of_step(&self, k: usize) -> usize {
        k / self.block_steps
    }

    /// The first look-ahead step of `block`.
    pub fn first_step(&self, block: usize) -> usize {
        block * self.block_steps
    }

    /// Offset of quadrotor `quad`'s control (its x component) in `block`.
    pub fn offset(&self, block: usize, quad: usize) -> usize {
        debug_assert!(block < self.blocks && quad < self.n);
        3 * (block * self.n + quad)
    }

    /// Index of component `axis` of quadrotor `quad`'s control in `block`.
    pub fn index(&self, block: usize, quad: usize, axis: usize) -> usize {
        debug_assert!(axis < 3);
        self.offset(block, quad) + axis
    }

    /// The 3n entries of `block` in `z`.
    pub fn block<'z>(&self, z: &'z [f64], block: usize) -> &'z [f64] {
        let o = self.offset(block, 0);
        &z[o..o + 3 * self.n]
    }

    /// Quadrotor `quad`'s control in `block` of `z`.
    pub fn control(&self, z: &[f64], block: usize, quad: usize) -> Vector3<f64> {
        let o = self.offset(block, quad);
        Vector3::new(z[o], z[o + 1], z[o + 2])
    }

    /// Writes quadrotor `quad`'s control `u` into `block` of `z`.
    pub fn set_control(&self, z: &mut [f64], block: usize, quad: usize, u: &Vector3<f64>) {
        let o = self.offset(block, quad);
        z[o..o + 3].copy_from_slice(u.as_slice());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_variable_has_one_index_and_blocks_cover_the_look_ahead() {
        let d = DecisionLayout::new(4, 3, 2);
        assert_eq!((d.dim(), d.lookahead()), (36, 6));
        let mut seen = vec![false; d.dim()];
        for block in 0..d.blocks() {
            for quad in 0..d.quadrotors() {
                for axis in 0..3 {
                    let i = d.index(block, quad, axis);
                    assert!(!seen[i], "index {i} twice");
                    seen[i] = true;
                }
            }
        }
        assert!(seen.iter().all(|s| *s));
        assert_eq!((0..6).map(|k| d.block_of_step(k)).collect::<Vec<_>>(), [0, 0, 1, 1, 2, 2]);
        assert_eq!(d.first_step(2), 4);
        let mut z = vec![0.0; d.dim()];
        d.set_control(&mut z, 1, 2, &Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(d.control(&z, 1, 2), Vector3::new(1.0, 2.0, 3.0));
        // Block-major: quadrotor 2 of block 1 sits after block 0 (12 entries) and 2 quadrotors.
        assert_eq!(&z[18..21], &[1.0, 2.0, 3.0]);
        assert_eq!(d.block(&z, 1)[6..9], [1.0, 2.0, 3.0]);
    }
}
