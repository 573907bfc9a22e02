//! Traversal of obvhs's compressed wide BVH (CWBVH, Ylitie, Karras and Laine, HPG 2017, Alg. 1) with
//! a conservative child-box test and a stack without a depth limit.
//!
//! obvhs's own `traverse!` keeps a fixed 32-entry stack without bounds checks; degenerate input
//! (thousands of overlapping triangles) builds deeper trees, so this loop spills to the heap instead.

use glam::{uvec2, UVec2, Vec3A};
use obvhs::cwbvh::node::{extract_byte64, CwBvhNode};
use obvhs::cwbvh::CwBvh;
use obvhs::ray::Ray;

/// Relative rounding bound for the slab arithmetic below: three roundings (a difference, a product
/// and a sum), each at most half an ulp, with room to spare.
const SLAB_ROUNDING: f32 = 4.0 * f32::EPSILON;

/// Quantized child boxes are built from `f32` differences that can round down by ~3e-5 of a
/// quantum; this many quanta of slack cover it.
const QUANTIZATION_SLACK: f32 = 1e-3;

/// Conservative ray/child-box test for a CwBvh node (the slab test of obvhs's
/// `CwBvhNode::intersect_ray_basic`, after Ylitie et al. 2017), widened by a bound on its own rounding
/// error so that a ray touching a box is never culled (Ize, "Robust BVH Ray Traversal", JCGT 2013,
/// makes the same argument for uncompressed boxes). Returns obvhs's hit mask.
#[inline(always)]
pub(super) fn intersect_node(node: &CwBvhNode, ray: &Ray, oct_inv4: u32) -> u32 {
    let adjusted_dir_inv = node.compute_extent() * ray.inv_direction;
    let adjusted_origin = (Vec3A::from(node.p) - ray.origin) * ray.inv_direction;
    let slack = SLAB_ROUNDING * adjusted_origin.abs()
        + (SLAB_ROUNDING * 256.0 + QUANTIZATION_SLACK) * adjusted_dir_inv.abs();
    let planes = [
        (&node.child_min_x, &node.child_max_x),
        (&node.child_min_y, &node.child_max_y),
        (&node.child_min_z, &node.child_max_z),
    ];
    let mut t_min = [ray.tmin; 8];
    let mut t_max = [ray.tmax; 8];
    for (k, (lo, hi)) in planes.into_iter().enumerate() {
        let (near, far) = if ray.direction[k] < 0.0 {
            (hi, lo)
        } else {
            (lo, hi)
        };
        let (scale, offset, margin) = (adjusted_dir_inv[k], adjusted_origin[k], slack[k]);
        for child in 0..8 {
            let entry = f32::from(near[child]) * scale + offset - margin;
            let exit = f32::from(far[child]) * scale + offset + margin;
            t_min[child] = if entry > t_min[child] {
                entry
            } else {
                t_min[child]
            };
            t_max[child] = if exit < t_max[child] {
                exit
            } else {
                t_max[child]
            };
        }
    }
    let (child_bits8, bit_index8) = node.get_child_and_index_bits(oct_inv4);
    let mut hit_mask = 0;
    for child in 0..8 {
        if t_min[child] <= t_max[child] {
            hit_mask |= extract_byte64(child_bits8, child) << extract_byte64(bit_index8, child);
        }
    }
    hit_mask
}

/// Entries kept inline before the stack spills to the heap (a CWBVH of 10⁹ triangles is ~12 deep).
const INLINE_STACK: usize = 48;

/// The traversal stack of node groups: inline first, then a heap spill for pathological depths.
pub(super) struct TraversalStack {
    inline: [UVec2; INLINE_STACK],
    len: usize,
    spill: Vec<UVec2>,
}

impl TraversalStack {
    pub(super) fn new() -> Self {
        Self {
            inline: [UVec2::ZERO; INLINE_STACK],
            len: 0,
            spill: Vec::new(),
        }
    }

    #[inline(always)]
    fn push(&mut self, group: UVec2) {
        if self.len < INLINE_STACK {
            self.inline[self.len] = group;
            self.len += 1;
        } else {
            self.spill.push(group);
        }
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<UVec2> {
        if let Some(group) = self.spill.pop() {
            return Some(group);
        }
        self.len = self.len.checked_sub(1)?;
        Some(self.inline[self.len])
    }
}

/// Index of the highest set bit (`value ≠ 0`).
#[inline(always)]
fn highest_bit(value: u32) -> u32 {
    31 - value.leading_zeros()
}

/// The octant of a direction, replicated into four bytes, as CWBVH child ordering expects.
#[inline(always)]
pub(super) fn octant_inv4(direction: Vec3A) -> u32 {
    let negative = (u32::from(direction.x < 0.0) << 2)
        | (u32::from(direction.y < 0.0) << 1)
        | u32::from(direction.z < 0.0);
    (7 - negative) * 0x0101_0101
}

/// Visits the CWBVH in near-to-far order: `node_hits(node)` returns obvhs's child hit mask for a
/// node (internal children in the high byte, leaf primitives in the low 24 bits), and `primitive`
/// is called with each primitive slot (an index into `primitive_indices`) of every leaf reached.
/// `node_hits` may tighten its test as `primitive` finds hits (closest-hit culling).
#[inline(always)]
pub(super) fn traverse(
    bvh: &CwBvh,
    oct_inv4: u32,
    stack: &mut TraversalStack,
    mut node_hits: impl FnMut(&CwBvhNode) -> u32,
    mut primitive: impl FnMut(usize),
) {
    if bvh.nodes.is_empty() {
        return;
    }
    stack.len = 0;
    stack.spill.clear();
    // The root is the only child of a virtual group based at node 0.
    let mut nodes = uvec2(0, 0x8000_0000);
    let mut primitives = UVec2::ZERO;
    loop {
        while primitives.y != 0 {
            let bit = highest_bit(primitives.y);
            primitives.y &= !(1 << bit);
            primitive((primitives.x + bit) as usize);
        }
        if nodes.y & 0xff00_0000 != 0 {
            let hits = nodes.y;
            let child_bit = highest_bit(hits);
            nodes.y &= !(1 << child_bit);
            if nodes.y & 0xff00_0000 != 0 {
                stack.push(nodes);
            }
            let slot = (child_bit - 24) ^ (oct_inv4 & 0xff);
            let relative = (hits & !(u32::MAX << slot)).count_ones();
            let node = &bvh.nodes[(nodes.x + relative) as usize];
            let mask = node_hits(node);
            nodes = uvec2(
                node.child_base_idx,
                (mask & 0xff00_0000) | u32::from(node.imask),
            );
            primitives = uvec2(node.primitive_base_idx, mask & 0x00ff_ffff);
        } else {
            nodes = UVec2::ZERO;
        }
        if primitives.y == 0 && nodes.y & 0xff00_0000 == 0 {
            match stack.pop() {
                Some(group) => nodes = group,
                None => return,
            }
        }
    }
}
