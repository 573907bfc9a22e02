//! Two-level acceleration on obvhs: one compressed wide BVH (`CwBvh`) per mesh (BLAS), one over the
//! instances' world bounds (TLAS), nested traversal through the inverse instance sandwich, and the
//! watertight ray/triangle test of Woop, Benthin and Wald (JCGT 2013).
//!
//! Closest hits are totally ordered by `(t, instance, primitive)`, so the answer never depends on the
//! BVH's shape or traversal order: a brute-force loop over all triangles gives the identical hit.

use crate::scene::{Mesh, Scene};
use crate::transform::InstanceTransform;
use glam::{DVec3, UVec2, Vec2, Vec3A};
use obvhs::{
    aabb::Aabb,
    cwbvh::builder::build_cwbvh,
    cwbvh::builder::build_cwbvh_from_tris,
    cwbvh::node::{extract_byte64, CwBvhNode},
    cwbvh::CwBvh,
    ray::Ray,
    traverse,
    triangle::Triangle,
    BvhBuildParams,
};
use std::time::Duration;

/// Hits with a ray parameter (= mass) below this are ignored: the ray tracer's near plane in mass.
/// The node test clips at the same value.
pub const NEAR_MASS: f32 = 1e-4;

/// obvhs's traversal stack holds 32 entries and does not check bounds; one entry per level is used.
const MAX_BVH_DEPTH: usize = 31;

/// Smallest direction component magnitude used for the reciprocal, so that box tests never form
/// `0 · ∞` (NaN) for axis-parallel rays.
const MIN_DIRECTION: f32 = 1e-20;

/// Errors from building the acceleration structures.
#[derive(Debug, thiserror::Error)]
pub enum AccelError {
    /// A BVH deeper than obvhs's fixed traversal stack would overflow it.
    #[error(
        "the BVH of {what} is {depth} levels deep; obvhs traverses at most {MAX_BVH_DEPTH} (degenerate geometry?)"
    )]
    TooDeep { what: String, depth: usize },
}

/// The closest hit of a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Index of the instance in the scene's instance order.
    pub instance: u32,
    /// Index of the triangle in its mesh's (OBJ) triangle order.
    pub primitive: u32,
    /// Ray parameter along the (unnormalised) world direction; for a primary ray, the mass.
    pub t: f32,
    /// Barycentric weights of the triangle's second and third vertices.
    pub barycentrics: Vec2,
}

impl Hit {
    /// The total order of hits: nearer first, then lower instance, then lower primitive.
    fn is_before(&self, other: &Hit) -> bool {
        (self.t, self.instance, self.primitive) < (other.t, other.instance, other.primitive)
    }
}

/// A ray in world space, in double precision (camera rays are generated in `f64`).
#[derive(Clone, Copy, Debug)]
pub struct WorldRay {
    pub origin: DVec3,
    pub direction: DVec3,
}

/// A ray prepared for one space: obvhs's box-test form plus Woop's shear, as dot-product rows.
#[derive(Clone, Copy, Debug)]
struct PreparedRay {
    ray: Ray,
    /// `e_kx − Sx·e_kz`: `A·shear_x = A[kx] − Sx·A[kz]` exactly (the other products are 0 or exact).
    shear_x: Vec3A,
    /// `e_ky − Sy·e_kz`.
    shear_y: Vec3A,
    /// `Sz·e_kz`.
    scale_z: Vec3A,
}

fn safe_reciprocal(d: f32) -> f32 {
    let magnitude = d.abs().max(MIN_DIRECTION);
    1.0 / magnitude.copysign(d)
}

/// The unit vector along axis `k`.
fn axis(k: usize) -> Vec3A {
    Vec3A::AXES[k]
}

impl PreparedRay {
    fn new(origin: DVec3, direction: DVec3) -> Self {
        let origin = origin.as_vec3a();
        let direction = direction.as_vec3a();
        let inv_direction = Vec3A::new(
            safe_reciprocal(direction.x),
            safe_reciprocal(direction.y),
            safe_reciprocal(direction.z),
        );
        let ray = Ray {
            origin,
            direction,
            inv_direction,
            tmin: NEAR_MASS,
            tmax: f32::INFINITY,
        };
        // Woop et al.: kz is the dominant axis; kx, ky follow cyclically, swapped for a negative
        // dz so that the winding of the sheared triangle is preserved.
        let kz = direction.abs().max_position();
        let (mut kx, mut ky) = ((kz + 1) % 3, (kz + 2) % 3);
        if direction[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        let dz = direction[kz];
        Self {
            ray,
            shear_x: axis(kx) - (direction[kx] / dz) * axis(kz),
            shear_y: axis(ky) - (direction[ky] / dz) * axis(kz),
            scale_z: (1.0 / dz) * axis(kz),
        }
    }

    /// Woop–Benthin–Wald watertight intersection (JCGT 2(1), 2013, Fig. 1): the triangle is sheared
    /// into ray space, the 2D edge functions decide coverage, and an edge function that rounds to
    /// exactly zero is recomputed in `f64`. Returns `(t, b1, b2)` for `t` in `[NEAR_MASS, t_max]`.
    #[inline(always)]
    fn intersect(&self, tri: &[Vec3A; 3], t_max: f32) -> Option<(f32, Vec2)> {
        let o = self.ray.origin;
        let (a, b, c) = (tri[0] - o, tri[1] - o, tri[2] - o);
        let (ax, ay) = (a.dot(self.shear_x), a.dot(self.shear_y));
        let (bx, by) = (b.dot(self.shear_x), b.dot(self.shear_y));
        let (cx, cy) = (c.dot(self.shear_x), c.dot(self.shear_y));
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || v == 0.0 || w == 0.0 {
            let edge = |px: f32, py: f32, qx: f32, qy: f32| {
                (f64::from(px) * f64::from(qy) - f64::from(py) * f64::from(qx)) as f32
            };
            u = edge(cx, cy, bx, by);
            v = edge(ax, ay, cx, cy);
            w = edge(bx, by, ax, ay);
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let (az, bz, cz) = (
            a.dot(self.scale_z),
            b.dot(self.scale_z),
            c.dot(self.scale_z),
        );
        let t = (u * az + v * bz + w * cz) / det;
        if !(t >= NEAR_MASS && t <= t_max && t.is_finite()) {
            return None;
        }
        Some((t, Vec2::new(v, w) / det))
    }
}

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
fn intersect_node(node: &CwBvhNode, ray: &Ray, oct_inv4: u32) -> u32 {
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

/// Depth (in levels) of a CwBvh, counting the root as 1.
fn cwbvh_depth(bvh: &CwBvh) -> usize {
    if bvh.nodes.is_empty() {
        return 0;
    }
    let mut deepest = 0;
    let mut stack = vec![(0usize, 1usize)];
    while let Some((index, depth)) = stack.pop() {
        deepest = deepest.max(depth);
        let node = &bvh.nodes[index];
        stack.extend(
            (0..8)
                .filter(|&child| node.imask & (1 << child) != 0)
                .map(|child| (node.child_node_index(child) as usize, depth + 1)),
        );
    }
    deepest
}

fn checked_depth(bvh: &CwBvh, what: impl FnOnce() -> String) -> Result<(), AccelError> {
    let depth = cwbvh_depth(bvh);
    if depth > MAX_BVH_DEPTH {
        return Err(AccelError::TooDeep {
            what: what(),
            depth,
        });
    }
    Ok(())
}

/// One mesh's BVH with its triangles laid out in BVH leaf order.
pub struct Blas {
    bvh: CwBvh,
    /// Triangle vertices, indexed by the BVH's primitive slot.
    triangles: Vec<[Vec3A; 3]>,
    /// The mesh (OBJ) triangle index of each primitive slot.
    triangle_ids: Vec<u32>,
}

impl Blas {
    /// Builds the BLAS of a mesh, leaving degenerate (zero-area) triangles out.
    pub fn build(mesh: &Mesh, params: BvhBuildParams) -> Result<Self, AccelError> {
        let (ids, tris): (Vec<u32>, Vec<Triangle>) = (0..mesh.triangles.len())
            .filter(|&i| !mesh.is_degenerate(i))
            .map(|i| {
                let [v0, v1, v2] = mesh.triangle_vertices(i).map(Vec3A::from);
                (i as u32, Triangle { v0, v1, v2 })
            })
            .unzip();
        let bvh = if tris.is_empty() {
            CwBvh::default()
        } else {
            build_cwbvh_from_tris(&tris, params, &mut Duration::default())
        };
        checked_depth(&bvh, || format!("mesh '{}'", mesh.name))?;
        let order = bvh.primitive_indices.iter().map(|&p| p as usize);
        let triangles = order
            .clone()
            .map(|p| [tris[p].v0, tris[p].v1, tris[p].v2])
            .collect();
        let triangle_ids = order.map(|p| ids[p]).collect();
        Ok(Self {
            bvh,
            triangles,
            triangle_ids,
        })
    }

    /// Closest hit in instance space, improving `best` (which carries the current `t_max`).
    fn closest_hit(&self, ray: &PreparedRay, instance: u32, best: &mut Option<Hit>) {
        if self.bvh.nodes.is_empty() {
            return;
        }
        let mut box_ray = ray.ray;
        box_ray.tmax = best.map_or(f32::INFINITY, |h| h.t);
        let mut state = self.bvh.new_traversal(box_ray.direction);
        let mut node;
        traverse!(
            self.bvh,
            node,
            state,
            intersect_node(node, &box_ray, state.oct_inv4),
            {
                let slot = state.primitive_id as usize;
                if let Some((t, barycentrics)) = ray.intersect(&self.triangles[slot], box_ray.tmax)
                {
                    let hit = Hit {
                        instance,
                        primitive: self.triangle_ids[slot],
                        t,
                        barycentrics,
                    };
                    if best.is_none_or(|b| hit.is_before(&b)) {
                        *best = Some(hit);
                        box_ray.tmax = t;
                    }
                }
            }
        );
    }

    /// Bytes used by the BVH nodes, primitive indices and triangle data.
    pub fn memory_bytes(&self) -> usize {
        self.bvh.nodes.len() * size_of::<CwBvhNode>()
            + self.bvh.primitive_indices.len() * 4
            + self.triangles.len() * size_of::<[Vec3A; 3]>()
            + self.triangle_ids.len() * 4
    }
}

struct InstanceEntry {
    blas: usize,
    transform: InstanceTransform,
}

/// The whole scene's two-level acceleration structure.
pub struct Accel {
    blases: Vec<Blas>,
    instances: Vec<InstanceEntry>,
    tlas: CwBvh,
}

impl Accel {
    /// Builds one BLAS per mesh and the TLAS over the instances' world bounds.
    pub fn build(scene: &Scene, params: BvhBuildParams) -> Result<Self, AccelError> {
        use rayon::prelude::*;
        let blases = scene
            .meshes
            .par_iter()
            .map(|mesh| Blas::build(mesh, params))
            .collect::<Result<Vec<_>, _>>()?;
        let instances: Vec<InstanceEntry> = scene
            .instances
            .iter()
            .map(|inst| InstanceEntry {
                blas: inst.mesh,
                transform: inst.transform,
            })
            .collect();
        let bounds: Vec<Aabb> = scene
            .instances
            .iter()
            .map(|inst| world_bounds(&scene.meshes[inst.mesh], &inst.transform))
            .collect();
        let tlas = if bounds.is_empty() {
            CwBvh::default()
        } else {
            build_cwbvh(&bounds, params, &mut Duration::default())
        };
        checked_depth(&tlas, || "the instances (TLAS)".to_string())?;
        Ok(Self {
            blases,
            instances,
            tlas,
        })
    }

    /// The closest hit along a world ray with `t ≥ NEAR_MASS`, or `None`.
    ///
    /// The TLAS is traversed with the world ray; at each instance leaf the ray is carried into
    /// instance space by the inverse sandwich (same `t`) and that instance's BLAS is traversed.
    pub fn intersect(&self, world: &WorldRay) -> Option<Hit> {
        let mut best = None;
        if self.tlas.nodes.is_empty() {
            return best;
        }
        let prepared = PreparedRay::new(world.origin, world.direction);
        let mut box_ray = prepared.ray;
        let mut state = self.tlas.new_traversal(box_ray.direction);
        let mut node;
        traverse!(
            self.tlas,
            node,
            state,
            intersect_node(node, &box_ray, state.oct_inv4),
            {
                let instance = self.tlas.primitive_indices[state.primitive_id as usize];
                self.intersect_instance(world, instance, &mut best);
                box_ray.tmax = best.map_or(f32::INFINITY, |h: Hit| h.t);
            }
        );
        best
    }

    fn intersect_instance(&self, world: &WorldRay, instance: u32, best: &mut Option<Hit>) {
        let entry = &self.instances[instance as usize];
        let local = PreparedRay::new(
            entry.transform.local_from_world_point(world.origin),
            entry.transform.local_from_world_vector(world.direction),
        );
        self.blases[entry.blas].closest_hit(&local, instance, best);
    }

    /// The reference answer: every triangle of every instance, no BVH. For tests.
    pub fn intersect_brute_force(&self, world: &WorldRay) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for (index, entry) in self.instances.iter().enumerate() {
            let local = PreparedRay::new(
                entry.transform.local_from_world_point(world.origin),
                entry.transform.local_from_world_vector(world.direction),
            );
            let blas = &self.blases[entry.blas];
            for (slot, tri) in blas.triangles.iter().enumerate() {
                let t_max = best.map_or(f32::INFINITY, |h| h.t);
                if let Some((t, barycentrics)) = local.intersect(tri, t_max) {
                    let hit = Hit {
                        instance: index as u32,
                        primitive: blas.triangle_ids[slot],
                        t,
                        barycentrics,
                    };
                    if best.is_none_or(|b| hit.is_before(&b)) {
                        best = Some(hit);
                    }
                }
            }
        }
        best
    }

    /// Bytes used by all BVHs and triangle data.
    pub fn memory_bytes(&self) -> usize {
        self.blases.iter().map(Blas::memory_bytes).sum::<usize>()
            + self.tlas.nodes.len() * size_of::<CwBvhNode>()
    }

    /// Depth of the deepest BVH (for tests and statistics).
    pub fn max_depth(&self) -> usize {
        self.blases
            .iter()
            .map(|b| cwbvh_depth(&b.bvh))
            .chain([cwbvh_depth(&self.tlas)])
            .max()
            .unwrap_or(0)
    }
}

/// Conservative world bounds of an instance: the 8 transformed corners of the mesh's local box,
/// computed in `f64` and widened by a relative margin before rounding to `f32`.
fn world_bounds(mesh: &Mesh, transform: &InstanceTransform) -> Aabb {
    let (lo, hi) = mesh.bounds();
    let mut min = DVec3::splat(f64::INFINITY);
    let mut max = DVec3::splat(f64::NEG_INFINITY);
    for corner in 0..8 {
        let pick = |bit: usize, l: f64, h: f64| if corner & bit != 0 { h } else { l };
        let local = DVec3::new(
            pick(1, lo.x, hi.x),
            pick(2, lo.y, hi.y),
            pick(4, lo.z, hi.z),
        );
        let world = transform.world_from_local_point(local);
        min = min.min(world);
        max = max.max(world);
    }
    let margin = (max - min)
        .max_element()
        .max(min.abs().max(max.abs()).max_element())
        * 1e-6;
    Aabb::new(
        (min - DVec3::splat(margin)).as_vec3a(),
        (max + DVec3::splat(margin)).as_vec3a(),
    )
}

#[cfg(test)]
mod tests;
