//! The fast collapse of a binary BVH into obvhs's compressed 8-wide BVH: each wide node takes its
//! binary node's two children and repeatedly opens the child with the largest surface area until
//! it has eight; subtrees of at most `MAX_LEAF` primitives become leaves. One linear pass, against
//! the surface-area-optimal dynamic programme of `obvhs::cwbvh::bvh2_to_cwbvh` (Ylitie, Karras and
//! Laine, HPG 2017, §4), which costs twice as long as the PLOC build itself on a million triangles.
//!
//! Wide nodes are quantized exactly as obvhs quantizes them (8-bit child planes on a power-of-two
//! grid anchored at the node's minimum corner).

use glam::Vec3A;
use obvhs::aabb::Aabb;
use obvhs::bvh2::Bvh2;
use obvhs::cwbvh::node::CwBvhNode;
use obvhs::cwbvh::CwBvh;

/// Most primitives in one leaf of a CWBVH node (its child metadata counts up to three).
pub const MAX_LEAF: u32 = 3;

/// Children of a wide node.
const WIDTH: usize = 8;

/// Collapses `bvh2` (PLOC's output: one primitive per binary leaf) into a CWBVH whose leaves hold
/// up to `MAX_LEAF` primitives each. The root's internal children are collapsed in parallel and
/// appended in slot order, so the layout does not depend on the thread count.
pub fn collapse(bvh2: &Bvh2) -> CwBvh {
    use rayon::prelude::*;
    if bvh2.nodes.is_empty() {
        return CwBvh::default();
    }
    let mut wide = empty_wide(bvh2, 0);
    let mut pending = Vec::new();
    let children = widest_children(bvh2, 0);
    wide.nodes[0] = encode(bvh2, 0, &children, &mut wide, &mut pending);
    let subtrees: Vec<CwBvh> = pending
        .par_iter()
        .map(|&(_, binary)| collapse_subtree(bvh2, binary))
        .collect();
    for (&(root_slot, _), subtree) in pending.iter().zip(subtrees) {
        append(&mut wide, root_slot, subtree);
    }
    wide
}

/// A CWBVH with one placeholder root for the binary subtree at `binary_index`.
fn empty_wide(bvh2: &Bvh2, binary_index: usize) -> CwBvh {
    CwBvh {
        nodes: vec![CwBvhNode::default()],
        primitive_indices: Vec::new(),
        total_aabb: *bvh2.nodes[binary_index].aabb(),
        exact_node_aabbs: None,
        uses_spatial_splits: bvh2.uses_spatial_splits,
    }
}

/// The collapse of the binary subtree at `binary_index` on its own (root at index 0).
fn collapse_subtree(bvh2: &Bvh2, binary_index: usize) -> CwBvh {
    let mut wide = empty_wide(bvh2, binary_index);
    // (wide node index, binary node index) pairs still to encode.
    let mut pending = vec![(0usize, binary_index)];
    while let Some((wide_index, binary_index)) = pending.pop() {
        let children = widest_children(bvh2, binary_index);
        wide.nodes[wide_index] = encode(bvh2, binary_index, &children, &mut wide, &mut pending);
    }
    wide
}

/// Puts a separately collapsed subtree in place: its root into the reserved slot `root_slot`, its
/// other nodes and its primitives after the ones already there, with their indices shifted.
fn append(wide: &mut CwBvh, root_slot: usize, subtree: CwBvh) {
    // A subtree's children are never its root, so local index k ≥ 1 lands at node_offset + k.
    let node_offset = wide.nodes.len() as u32 - 1;
    let primitive_offset = wide.primitive_indices.len() as u32;
    for (k, node) in subtree.nodes.iter().enumerate() {
        let shifted = CwBvhNode {
            child_base_idx: node.child_base_idx + node_offset,
            primitive_base_idx: node.primitive_base_idx + primitive_offset,
            ..*node
        };
        if k == 0 {
            wide.nodes[root_slot] = shifted;
        } else {
            wide.nodes.push(shifted);
        }
    }
    wide.primitive_indices.extend(subtree.primitive_indices);
}

/// The number of primitives under binary node `index` if it is at most `MAX_LEAF` (a leaf of the
/// wide BVH), found by visiting at most a handful of nodes; `None` if there are more.
fn small_subtree_count(bvh2: &Bvh2, index: usize) -> Option<u32> {
    let mut stack = [0usize; MAX_LEAF as usize + 1];
    let (mut depth, mut count) = (1, 0);
    stack[0] = index;
    while depth > 0 {
        depth -= 1;
        let node = &bvh2.nodes[stack[depth]];
        if node.is_leaf() {
            count += node.prim_count;
            if count > MAX_LEAF {
                return None;
            }
        } else if depth + 2 > stack.len() {
            return None;
        } else {
            stack[depth] = node.first_index as usize;
            stack[depth + 1] = node.first_index as usize + 1;
            depth += 2;
        }
    }
    Some(count)
}

/// Half the surface area of a box.
fn half_area(aabb: &Aabb) -> f32 {
    let d = (aabb.max - aabb.min).max(Vec3A::ZERO);
    d.x * d.y + d.y * d.z + d.z * d.x
}

/// A child of a wide node: its binary node and, for a leaf, its primitive count.
#[derive(Clone, Copy, Default)]
struct Child {
    binary: usize,
    leaf_count: Option<u32>,
    /// Half its box's surface area.
    area: f32,
}

impl Child {
    fn new(bvh2: &Bvh2, binary: usize) -> Self {
        Self {
            binary,
            leaf_count: small_subtree_count(bvh2, binary),
            area: half_area(bvh2.nodes[binary].aabb()),
        }
    }
}

/// The binary nodes that become the wide node's children: start from the two children of
/// `binary_index` (or the node itself if it is small enough to be one leaf) and open the largest
/// child that cannot be a leaf until there are eight or none is left to open.
fn widest_children(bvh2: &Bvh2, binary_index: usize) -> Children {
    let mut children = Children {
        slots: [Child::default(); WIDTH],
        len: 1,
    };
    children.slots[0] = Child::new(bvh2, binary_index);
    if children.slots[0].leaf_count.is_some() {
        return children;
    }
    let first = bvh2.nodes[binary_index].first_index as usize;
    children.slots[..2].copy_from_slice(&[Child::new(bvh2, first), Child::new(bvh2, first + 1)]);
    children.len = 2;
    while children.len < WIDTH {
        // The largest child that is not a leaf (the last of equals).
        let mut opened: Option<(usize, f32)> = None;
        for (k, child) in children.iter().enumerate() {
            let larger = |&(_, area): &(usize, f32)| child.area.total_cmp(&area).is_ge();
            if child.leaf_count.is_none() && opened.as_ref().is_none_or(larger) {
                opened = Some((k, child.area));
            }
        }
        let Some((slot, _)) = opened else {
            break;
        };
        let first = bvh2.nodes[children.slots[slot].binary].first_index as usize;
        children.slots[slot] = Child::new(bvh2, first);
        children.slots[children.len] = Child::new(bvh2, first + 1);
        children.len += 1;
    }
    children
}

/// Up to eight children of a wide node, in slot order.
struct Children {
    slots: [Child; WIDTH],
    len: usize,
}

impl std::ops::Deref for Children {
    type Target = [Child];
    fn deref(&self) -> &[Child] {
        &self.slots[..self.len]
    }
}

/// The smallest power of two `q` per axis with `255·q ≥ extent` (at least one of 1e-20 / 255),
/// found on the bits: the exponent of `extent/255`, plus one unless that is a power of two already.
fn quantum(extent: Vec3A) -> Vec3A {
    let scaled = extent.max(Vec3A::splat(1e-20)) * (1.0 / 255.0);
    Vec3A::from_array(scaled.to_array().map(|x| {
        let bits = x.to_bits();
        let exponent = bits >> 23;
        let power = if bits & 0x7f_ffff == 0 {
            exponent
        } else {
            exponent + 1
        };
        f32::from_bits(power << 23)
    }))
}

/// Quantizes the children's boxes into a CWBVH node (obvhs's encoding), appends the primitives of
/// its leaf children to `wide.primitive_indices`, reserves its internal children's nodes and
/// queues them on `pending`.
fn encode(
    bvh2: &Bvh2,
    binary_index: usize,
    children: &[Child],
    wide: &mut CwBvh,
    pending: &mut Vec<(usize, usize)>,
) -> CwBvhNode {
    let aabb = bvh2.nodes[binary_index].aabb();
    let mut node = CwBvhNode {
        p: aabb.min.into(),
        ..Default::default()
    };
    let quantum = quantum(aabb.max - aabb.min);
    let inv_quantum = quantum.recip();
    node.e = quantum.to_array().map(|q| (q.to_bits() >> 23) as u8);
    node.primitive_base_idx = wide.primitive_indices.len() as u32;
    node.child_base_idx = wide.nodes.len() as u32;
    let mut primitives = 0u32;
    for (slot, child) in children.iter().enumerate() {
        let child_box = bvh2.nodes[child.binary].aabb();
        let lo = ((child_box.min - aabb.min) * inv_quantum)
            .floor()
            .clamp(Vec3A::ZERO, Vec3A::splat(255.0));
        let hi = ((child_box.max - aabb.min) * inv_quantum)
            .ceil()
            .clamp(Vec3A::ZERO, Vec3A::splat(255.0));
        (
            node.child_min_x[slot],
            node.child_min_y[slot],
            node.child_min_z[slot],
        ) = (lo.x as u8, lo.y as u8, lo.z as u8);
        (
            node.child_max_x[slot],
            node.child_max_y[slot],
            node.child_max_z[slot],
        ) = (hi.x as u8, hi.y as u8, hi.z as u8);
        if let Some(count) = child.leaf_count {
            // Offset in the low five bits, the count in unary in the high three.
            let unary = match count {
                1 => 0b0010_0000,
                2 => 0b0110_0000,
                _ => 0b1110_0000,
            };
            node.child_meta[slot] = primitives as u8 | unary;
            primitives += count;
            push_primitives(bvh2, child.binary, &mut wide.primitive_indices);
        } else {
            node.imask |= 1 << slot;
            node.child_meta[slot] = (24 + slot as u8) | 0b0010_0000;
            pending.push((wide.nodes.len(), child.binary));
            wide.nodes.push(CwBvhNode::default());
        }
    }
    node
}

/// Appends the primitives under binary node `index` (a small subtree), left to right.
fn push_primitives(bvh2: &Bvh2, index: usize, out: &mut Vec<u32>) {
    let node = &bvh2.nodes[index];
    if node.is_leaf() {
        let first = node.first_index as usize;
        out.extend_from_slice(&bvh2.primitive_indices[first..first + node.prim_count as usize]);
    } else {
        push_primitives(bvh2, node.first_index as usize, out);
        push_primitives(bvh2, node.first_index as usize + 1, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bit-level quantum is obvhs's `2^⌈log2(extent/255)⌉`.
    #[test]
    fn quantum_is_the_next_power_of_two() {
        for extent in [
            1e-30f32, 1e-20, 3.0e-7, 0.5, 1.0, 255.0, 256.0, 1000.0, 7.3e12, 3e38,
        ] {
            let expected = (extent.max(1e-20) * (1.0 / 255.0)).log2().ceil().exp2();
            assert_eq!(quantum(Vec3A::splat(extent)).x, expected, "extent {extent}");
        }
    }
}
