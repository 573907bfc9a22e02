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
pub fn intersect_node(node: &CwBvhNode, ray: &Ray, oct_inv4: u32) -> u32 {
    let mut hits = child_box_hits(node, ray);
    let (child_bits8, bit_index8) = node.get_child_and_index_bits(oct_inv4);
    let mut hit_mask = 0;
    while hits != 0 {
        let child = hits.trailing_zeros() as usize;
        hits &= hits - 1;
        hit_mask |= extract_byte64(child_bits8, child) << extract_byte64(bit_index8, child);
    }
    hit_mask
}

/// The slab parameters of a node for a ray: per axis, the quantized plane `q` is crossed at
/// `q·scale + offset`, and `slack` bounds the rounding error of that expression.
#[inline(always)]
fn slab_parameters(node: &CwBvhNode, ray: &Ray) -> (Vec3A, Vec3A, Vec3A) {
    let scale = node.compute_extent() * ray.inv_direction;
    let offset = (Vec3A::from(node.p) - ray.origin) * ray.inv_direction;
    let slack =
        SLAB_ROUNDING * offset.abs() + (SLAB_ROUNDING * 256.0 + QUANTIZATION_SLACK) * scale.abs();
    (scale, offset, slack)
}

/// The node's quantized child planes per axis, `(near, far)` along the ray's direction.
#[inline(always)]
fn child_planes<'a>(node: &'a CwBvhNode, ray: &Ray) -> [(&'a [u8; 8], &'a [u8; 8]); 3] {
    let planes = [
        (&node.child_min_x, &node.child_max_x),
        (&node.child_min_y, &node.child_max_y),
        (&node.child_min_z, &node.child_max_z),
    ];
    std::array::from_fn(|k| {
        let (lo, hi) = planes[k];
        if ray.direction[k] < 0.0 {
            (hi, lo)
        } else {
            (lo, hi)
        }
    })
}

/// Bit `c` set when the ray's interval `[tmin, tmax]` meets child `c`'s widened box; SSE2, four
/// children per instruction (the u8 planes widened to f32 by unpacking, not one by one).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn child_box_hits(node: &CwBvhNode, ray: &Ray) -> u32 {
    use std::arch::x86_64::*;
    let (scale, offset, slack) = slab_parameters(node, ray);
    // SAFETY: SSE2 is part of the x86_64 baseline; the loads read exactly the 8 bytes of a plane.
    unsafe {
        let zero = _mm_setzero_si128();
        let widen = |bytes: &[u8; 8]| {
            let words = _mm_unpacklo_epi8(_mm_loadl_epi64(bytes.as_ptr().cast()), zero);
            [
                _mm_cvtepi32_ps(_mm_unpacklo_epi16(words, zero)),
                _mm_cvtepi32_ps(_mm_unpackhi_epi16(words, zero)),
            ]
        };
        let mut t_min = [_mm_set1_ps(ray.tmin); 2];
        let mut t_max = [_mm_set1_ps(ray.tmax); 2];
        for (k, (near, far)) in child_planes(node, ray).into_iter().enumerate() {
            let (near, far) = (widen(near), widen(far));
            let s = _mm_set1_ps(scale[k]);
            let (o, m) = (_mm_set1_ps(offset[k]), _mm_set1_ps(slack[k]));
            for half in 0..2 {
                let entry = _mm_sub_ps(_mm_add_ps(_mm_mul_ps(near[half], s), o), m);
                let exit = _mm_add_ps(_mm_add_ps(_mm_mul_ps(far[half], s), o), m);
                t_min[half] = _mm_max_ps(t_min[half], entry);
                t_max[half] = _mm_min_ps(t_max[half], exit);
            }
        }
        let low = _mm_movemask_ps(_mm_cmple_ps(t_min[0], t_max[0]));
        let high = _mm_movemask_ps(_mm_cmple_ps(t_min[1], t_max[1]));
        (low | (high << 4)) as u32
    }
}

/// Portable version of the same test, one child at a time.
#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn child_box_hits(node: &CwBvhNode, ray: &Ray) -> u32 {
    let (scale, offset, slack) = slab_parameters(node, ray);
    let mut t_min = [ray.tmin; 8];
    let mut t_max = [ray.tmax; 8];
    for (k, (near, far)) in child_planes(node, ray).into_iter().enumerate() {
        for child in 0..8 {
            let entry = f32::from(near[child]) * scale[k] + offset[k] - slack[k];
            let exit = f32::from(far[child]) * scale[k] + offset[k] + slack[k];
            t_min[child] = t_min[child].max(entry);
            t_max[child] = t_max[child].min(exit);
        }
    }
    (0..8)
        .filter(|&c| t_min[c] <= t_max[c])
        .fold(0, |m, c| m | (1 << c))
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
pub fn octant_inv4(direction: Vec3A) -> u32 {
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
