//! Two-level acceleration on obvhs: one compressed wide BVH (`CwBvh`) per mesh (BLAS), one over the
//! instances' world bounds (TLAS), nested traversal through the inverse instance sandwich, and the
//! watertight ray/triangle test of Woop, Benthin and Wald (JCGT 2013).
//!
//! Closest hits are totally ordered by `(t, instance, primitive)`, so the answer never depends on the
//! BVH's shape or traversal order: a brute-force loop over all triangles gives the identical hit.

mod coherent;
mod collapse;
mod traversal;
mod triangle;

/// The hot kernels, public for the benchmarks: the watertight ray/triangle test with its per-ray
/// set-up, and the conservative ray/child-box test of a CWBVH node.
pub mod kernels {
    pub use super::traversal::{intersect_node, octant_inv4};
    pub use super::triangle::PreparedRay;
}

use crate::camera::Camera;
use crate::scene::{face_normal, Mesh, Scene};
use crate::transform::InstanceTransform;
use glam::{DVec3, Vec2, Vec3, Vec3A};
use obvhs::{
    aabb::Aabb, bvh2::reinsertion::ReinsertionOptimizer, cwbvh::bvh2_to_cwbvh::bvh2_to_cwbvh,
    cwbvh::node::CwBvhNode, cwbvh::CwBvh, ploc::PlocBuilder, triangle::Triangle, Boundable,
    BvhBuildParams,
};
use std::cell::Cell;
use std::collections::HashSet;
use std::hash::BuildHasherDefault;
use traversal::{intersect_node, octant_inv4, traverse, TraversalStack};
use triangle::{f32_ulp, Frame, PreparedRay};

/// BVH build quality: a trade of build time against trace time (both measured by `quatrace bench`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BvhQuality {
    /// obvhs's `very_fast_build` PLOC (smallest search radius) without its reinsertion pass (which
    /// made packets no faster), collapsed to 8-wide by opening the largest child (one linear pass).
    #[default]
    Fast,
    /// obvhs's `medium_build` PLOC (wider search, more reinsertion), collapsed to 8-wide by obvhs's
    /// surface-area-optimal conversion.
    High,
}

impl std::fmt::Display for BvhQuality {
    /// The name `--bvh` takes.
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(match self {
            Self::Fast => "fast",
            Self::High => "high",
        })
    }
}

impl BvhQuality {
    /// The quality `render` builds without `--bvh`: `high` where colour traces many rays per
    /// pixel (lights, mirrors, samples), else `fast` (its build time would dominate).
    pub fn default_for(scene: &Scene) -> BvhQuality {
        if scene.lighting.traces_single_rays() {
            BvhQuality::High
        } else {
            BvhQuality::Fast
        }
    }

    /// The build settings of this quality.
    pub fn settings(self) -> BuildSettings {
        match self {
            Self::Fast => BuildSettings {
                params: BvhBuildParams {
                    reinsertion_batch_ratio: 0.0,
                    ..BvhBuildParams::very_fast_build()
                },
                collapse: Collapse::LargestChild,
            },
            Self::High => BuildSettings {
                params: BvhBuildParams::medium_build(),
                collapse: Collapse::SurfaceArea,
            },
        }
    }
}

/// How the binary PLOC tree becomes the 8-wide BVH.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Collapse {
    /// `collapse::collapse`: open the largest child until eight (linear time).
    LargestChild,
    /// obvhs's `bvh2_to_cwbvh`: the surface-area-optimal collapse (a dynamic programme; children
    /// ordered for single-ray traversal).
    SurfaceArea,
}

/// Everything a BVH build is given: obvhs's PLOC and reinsertion parameters (pre-splitting is not
/// used) and the collapse.
#[derive(Clone, Copy, Debug)]
pub struct BuildSettings {
    /// obvhs's PLOC build parameters.
    pub params: BvhBuildParams,
    /// How the binary BVH is collapsed to 8-wide nodes.
    pub collapse: Collapse,
}

/// Secondary rays (shadow rays, bounces, see-through continuations) ignore hits nearer than this
/// distance along the ray, whatever the length of their direction.
pub const SECONDARY_NEAR: f64 = 1e-4;

/// The closest hit of a ray.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Hit {
    /// Index of the instance in the scene's instance order.
    pub instance: u32,
    /// Index of the triangle in its mesh's (OBJ) triangle order.
    pub primitive: u32,
    /// Ray parameter along the (unnormalised) world direction from the watertight test, which
    /// orders hits.
    pub t: f32,
    /// The same ray parameter recomputed in `f64` on the hit triangle's plane; for a primary ray,
    /// the mass, which gives the depth `d = mass/sinθ`.
    pub mass: f64,
    /// Barycentric weights of the triangle's second and third vertices.
    pub barycentrics: Vec2,
    /// The triangle's unnormalised face normal in instance space, [`face_normal`].
    pub normal: DVec3,
}

impl Hit {
    /// The total order of hits: nearer first by the `f64` mass (the `f32` `t` of the watertight
    /// test can be off by percent on large triangles seen at grazing angles), then lower instance,
    /// then lower primitive — the rasterizer's order.
    fn is_before(&self, other: &Hit) -> bool {
        (self.mass, self.instance, self.primitive) < (other.mass, other.instance, other.primitive)
    }

    /// The ray parameter beyond which no box can hold a hit before this one: its mass, a hair
    /// larger (the box test is conservative, and rounds in `f32`).
    fn box_t_max(&self) -> f32 {
        (self.mass * (1.0 + 1e-6)) as f32
    }

    /// The `f32` watertight `t` beyond which no triangle can hit before this one: its mass with a
    /// margin over that test's error, so that the `f32` test never drops a hit that is nearer by
    /// mass (which then decides).
    fn triangle_t_max(&self) -> f32 {
        (self.mass as f32) * (1.0 + TRIANGLE_T_MARGIN)
    }
}

/// The relative margin of [`Hit::triangle_t_max`]: well over the `f32` watertight `t`'s error
/// (measured up to 1.75·10⁻² on 10⁵-unit triangles a camera grazes from 0.5 units above).
const TRIANGLE_T_MARGIN: f32 = 1.0 / 16.0;

/// `(box, triangle)` culling bounds of the current closest hit, if any.
fn cull_bounds(best: Option<Hit>) -> (f32, f32) {
    best.map_or((f32::INFINITY, f32::INFINITY), |h| {
        (h.box_t_max(), h.triangle_t_max())
    })
}

/// A ray in world space, in double precision (camera rays are generated in `f64`), and the least
/// ray parameter of a hit on it.
#[derive(Clone, Copy, Debug)]
pub struct WorldRay {
    /// The ray's origin `E`.
    pub origin: DVec3,
    /// The ray's (unnormalised) direction `D`: a hit is at `E + t·D`.
    pub direction: DVec3,
    /// Hits with a smaller ray parameter are ignored (the node test clips at the same value).
    pub near: f32,
}

impl WorldRay {
    /// A camera ray along `direction` (from [`Camera::ray_direction`]): its parameter is the mass,
    /// and its near limit the camera's near plane, [`Camera::near_mass`].
    pub fn from_camera(camera: &Camera, direction: DVec3) -> Self {
        Self {
            origin: camera.position,
            direction,
            near: camera.near_mass(),
        }
    }

    /// A secondary ray: hits nearer than [`SECONDARY_NEAR`] (a distance) are ignored.
    pub fn secondary(origin: DVec3, direction: DVec3) -> Self {
        Self {
            origin,
            direction,
            near: (SECONDARY_NEAR / direction.length()) as f32,
        }
    }
}

/// One mesh's BVH with its triangles laid out in BVH leaf order, in its own [`Frame`].
pub struct Blas {
    bvh: CwBvh,
    /// The coordinates of the BVH and the triangles.
    frame: Frame,
    /// The mesh's bounds in instance space, [`Mesh::bounds`].
    bounds: (DVec3, DVec3),
    /// Triangle vertices in the frame's coordinates, indexed by the BVH's primitive slot.
    triangles: Vec<[Vec3A; 3]>,
    /// The mesh (OBJ) triangle index of each primitive slot.
    triangle_ids: Vec<u32>,
    /// Repeats of an earlier triangle with the same three vertex positions, left out: the earlier
    /// one is hit at the same place and wins the tie on primitive index. (Thousands of copies would
    /// also make obvhs's PLOC builder quadratic.)
    duplicates: usize,
}

/// A fast, deterministic hasher for the position keys below (the multiply-rotate scheme of rustc's
/// FxHash); the keys come from the scene, so no adversary gains from collisions beyond slowness.
#[derive(Default)]
struct KeyHasher(u64);

impl std::hash::Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(word));
        }
    }
    fn write_u32(&mut self, value: u32) {
        self.write_u64(u64::from(value));
    }
    fn write_u64(&mut self, value: u64) {
        self.0 = (self.0.rotate_left(5) ^ value).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

/// More triangles than this with one identical bounding box make obvhs's PLOC builder quadratic:
/// all its merge costs tie, so each pass merges a single pair (50 000 such triangles: 8.8 s).
const MAX_TIED_BOXES: usize = 32;

/// Primitive bounding boxes, and the primitives grouped by a hash of their box's bits.
struct PrimitiveBoxes {
    boxes: Vec<Aabb>,
    /// `box hash << 32 | primitive index` (the hash's high 32 bits), sorted: primitives with
    /// identical boxes are adjacent, in index order. One `u64` per primitive sorts twice as fast
    /// as a pair.
    by_box: Vec<u64>,
}

impl PrimitiveBoxes {
    fn of<T: Boundable + Sync>(prims: &[T]) -> Self {
        use rayon::prelude::*;
        Self::from_boxes(prims.par_iter().map(Boundable::aabb).collect())
    }

    fn from_boxes(boxes: Vec<Aabb>) -> Self {
        use rayon::prelude::*;
        use std::hash::{BuildHasher, BuildHasherDefault};
        let hasher = BuildHasherDefault::<KeyHasher>::default();
        let mut by_box: Vec<u64> = boxes
            .par_iter()
            .enumerate()
            .map(|(i, b)| {
                let bits = [b.min.to_array(), b.max.to_array()].map(|v| v.map(f32::to_bits));
                hasher.hash_one(bits) & !u64::from(u32::MAX) | i as u64
            })
            .collect();
        rdst::RadixSort::radix_sort_unstable(&mut by_box);
        Self { boxes, by_box }
    }

    /// The groups of two or more primitives whose boxes hash alike (identical boxes, or a
    /// collision), each in index order.
    fn tied_groups(&self) -> impl Iterator<Item = impl Iterator<Item = u32> + '_> {
        self.by_box
            .chunk_by(|a, b| a >> 32 == b >> 32)
            .filter(|group| group.len() > 1)
            .map(|group| group.iter().map(|&key| key as u32))
    }

    /// The size of the largest group of primitives with identical boxes (1 if none share one).
    fn largest_tie(&self) -> usize {
        self.tied_groups()
            .map(Iterator::count)
            .max()
            .unwrap_or(usize::from(!self.boxes.is_empty()))
    }
}

/// The CwBvh of some primitives: PLOC over their boxes, reinsertion, then the collapse. When many
/// share one bounding box, PLOC is run on boxes shifted by tiny distinct offsets (which breaks its
/// ties) and every node is then refitted to the true boxes, so the tree is as valid as a normal
/// build.
fn build_bvh(prims: &PrimitiveBoxes, settings: BuildSettings) -> CwBvh {
    let boxes = &prims.boxes;
    if boxes.is_empty() {
        return CwBvh::default();
    }
    let params = settings.params;
    let tied = prims.largest_tie() > MAX_TIED_BOXES;
    let shifted: Vec<Aabb> = if tied {
        boxes
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let size = (b.max - b.min).max_element().max(f32::MIN_POSITIVE);
                let offset = tie_breaking_offset(i as u64) * (1e-3 * size);
                Aabb::new(b.min + offset, b.max + offset)
            })
            .collect()
    } else {
        Vec::new()
    };
    let ploc_boxes = if tied { &shifted } else { boxes };
    let indices = (0..boxes.len() as u32).collect();
    let mut bvh2 = PlocBuilder::with_capacity(boxes.len()).build(
        params.ploc_search_distance,
        ploc_boxes,
        indices,
        params.sort_precision,
        params.search_depth_threshold,
    );
    if tied {
        bvh2.init_primitives_to_nodes_if_uninit();
        for (i, b) in boxes.iter().enumerate() {
            let leaf = bvh2.primitives_to_nodes[i] as usize;
            bvh2.nodes[leaf].set_aabb(*b);
        }
        bvh2.refit_all();
    }
    if params.reinsertion_batch_ratio > 0.0 {
        ReinsertionOptimizer::default().run(&mut bvh2, params.reinsertion_batch_ratio, None);
    }
    match settings.collapse {
        Collapse::LargestChild => collapse::collapse(&bvh2),
        Collapse::SurfaceArea => bvh2_to_cwbvh(
            &bvh2,
            params.max_prims_per_leaf.clamp(1, collapse::MAX_LEAF),
            true,
            false,
        ),
    }
}

/// SplitMix64 (Steele, Lea and Flood 2014): the `i`-th output of the generator seeded with 0,
/// a well-mixed 64-bit value for any index; deterministic.
pub(crate) fn splitmix64(i: u64) -> u64 {
    let mut z = i.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A deterministic pseudo-random vector in [−1, 1]³ for index `i`.
fn tie_breaking_offset(i: u64) -> Vec3A {
    let z = splitmix64(i + 1);
    let unit = |bits: u64| (bits & 0xffff) as f32 / 32767.5 - 1.0;
    Vec3A::new(unit(z), unit(z >> 16), unit(z >> 32))
}

/// The indices (ascending) of the triangles `triangle(i)` whose boxes are `boxes` that repeat an
/// earlier one's three positions: repeats have identical boxes, so only the tied box groups are
/// searched.
fn repeated_triangles(triangle: impl Fn(u32) -> Triangle, boxes: &PrimitiveBoxes) -> Vec<u32> {
    let mut repeats = Vec::new();
    for group in boxes.tied_groups() {
        let mut seen: HashSet<_, BuildHasherDefault<KeyHasher>> = HashSet::default();
        repeats.extend(group.filter(|&i| !seen.insert(position_key(&triangle(i)))));
    }
    repeats.sort_unstable();
    repeats
}

/// `items` without the entries at `dropped` (ascending indices).
fn without<T>(items: Vec<T>, dropped: &[u32]) -> Vec<T> {
    if dropped.is_empty() {
        return items;
    }
    let mut dropped = dropped.iter().peekable();
    items
        .into_iter()
        .enumerate()
        .filter(|&(i, _)| {
            let drop = dropped.peek() == Some(&&(i as u32));
            if drop {
                dropped.next();
            }
            !drop
        })
        .map(|(_, item)| item)
        .collect()
}

/// The three vertex positions of a triangle as bits, in a canonical (sorted) order.
fn position_key(t: &Triangle) -> [[u32; 3]; 3] {
    let mut key = [t.v0, t.v1, t.v2].map(|v| v.to_array().map(f32::to_bits));
    key.sort_unstable();
    key
}

/// Per axis, the largest power of two that divides every vertex coordinate of the mesh: the ulp
/// of the least nonzero magnitude (a coordinate of larger magnitude has a larger ulp, a multiple
/// of it); 1 on an axis where every coordinate is 0.
fn coordinate_grid(mesh: &Mesh) -> DVec3 {
    use rayon::prelude::*;
    let nonzero = |p: &Vec3| {
        let magnitude = p.abs();
        Vec3::select(magnitude.cmpeq(Vec3::ZERO), Vec3::INFINITY, magnitude)
    };
    let least = (mesh.positions.par_iter())
        .map(nonzero)
        .reduce(|| Vec3::INFINITY, Vec3::min);
    DVec3::from_array(
        least
            .to_array()
            .map(|m| if m.is_finite() { f32_ulp(m) } else { 1.0 }),
    )
}

impl Blas {
    /// Builds the BLAS of a mesh in its [`Frame`], leaving degenerate (no ray can hit them; loading
    /// counts them) and duplicate triangles out.
    pub fn build(mesh: &Mesh, settings: BuildSettings) -> Self {
        use rayon::prelude::*;
        let bounds = mesh.bounds();
        let frame = Frame::of(bounds, coordinate_grid(mesh));
        // An f32 whose difference with every coordinate is exact: see Frame::of.
        let shift = frame.shift.as_vec3a();
        let in_frame = |v: Vec3| Vec3A::from(v) - shift;
        let triangle = |i: u32| {
            let [v0, v1, v2] = mesh.triangle_vertices(i as usize).map(in_frame);
            Triangle { v0, v1, v2 }
        };
        // The mesh's triangles kept, by index; no copy of them is made before the final order.
        let boxes_of = |ids: &[u32]| {
            PrimitiveBoxes::from_boxes(ids.par_iter().map(|&i| triangle(i).aabb()).collect())
        };
        let ids: Vec<u32> = (0..mesh.triangles.len() as u32)
            .into_par_iter()
            .filter(|&i| !mesh.is_degenerate(i as usize))
            .collect();
        let mut boxes = boxes_of(&ids);
        let repeats = repeated_triangles(|k| triangle(ids[k as usize]), &boxes);
        let ids = if repeats.is_empty() {
            ids
        } else {
            let ids = without(ids, &repeats);
            boxes = boxes_of(&ids);
            ids
        };
        let duplicates = repeats.len();
        let bvh = build_bvh(&boxes, settings);
        let (triangles, triangle_ids) = bvh
            .primitive_indices
            .par_iter()
            .map(|&p| {
                let id = ids[p as usize];
                let t = triangle(id);
                ([t.v0, t.v1, t.v2], id)
            })
            .unzip();
        Self {
            bvh,
            frame,
            bounds,
            triangles,
            triangle_ids,
            duplicates,
        }
    }

    /// Closest hit in instance space, improving `best` (which carries the current `t_max`).
    fn closest_hit(
        &self,
        ray: &PreparedRay,
        instance: u32,
        best: &mut Option<Hit>,
        stack: &mut TraversalStack,
    ) {
        let mut box_ray = ray.ray;
        let oct = octant_inv4(box_ray.direction);
        // (box bound from the f32 ray's shifted origin, triangle bound), updated only when the
        // closest hit changes.
        let local_bounds = |best: Option<Hit>| {
            let (boxes, triangles) = cull_bounds(best);
            (ray.relative_t(boxes), triangles)
        };
        let bounds = Cell::new(local_bounds(*best));
        traverse(
            &self.bvh,
            oct,
            stack,
            |node| {
                box_ray.tmax = bounds.get().0;
                intersect_node(node, &box_ray, oct)
            },
            |slot| {
                let hit = self.hit(ray, &self.triangles[slot], slot, instance, bounds.get().1);
                if let Some(hit) = hit.filter(|h| best.is_none_or(|b| h.is_before(&b))) {
                    *best = Some(hit);
                    bounds.set(local_bounds(Some(hit)));
                }
            },
        );
    }

    /// Any-hit traversal in instance space: `blocks(primitive, t)` is asked of the triangles hit
    /// with `t` in `[near, t_max]`, in traversal order, until one answers yes; whether one
    /// did.
    fn any_hit(
        &self,
        ray: &PreparedRay,
        t_max: f32,
        stack: &mut TraversalStack,
        blocks: &mut impl FnMut(u32, f32) -> bool,
    ) -> bool {
        let mut box_ray = ray.ray;
        box_ray.tmax = ray.relative_t(t_max);
        let oct = octant_inv4(box_ray.direction);
        let found = Cell::new(false);
        traverse(
            &self.bvh,
            oct,
            stack,
            until_found(&found, &box_ray, oct),
            |slot| {
                if !found.get() {
                    if let Some((t, _)) = ray.intersect(&self.triangles[slot], t_max) {
                        found.set(blocks(self.triangle_ids[slot], t));
                    }
                }
            },
        );
        found.get()
    }

    /// The watertight test of the triangle in primitive `slot`, as a hit of `instance`.
    #[inline(always)]
    fn hit(
        &self,
        ray: &PreparedRay,
        triangle: &[Vec3A; 3],
        slot: usize,
        instance: u32,
        t_max: f32,
    ) -> Option<Hit> {
        let (t, barycentrics) = ray.intersect(triangle, t_max)?;
        let vertices = triangle.map(|v| v.as_dvec3());
        let normal = face_normal(vertices);
        let mass = ray.precise_t(vertices[0], normal);
        // The near plane is decided in f64, as the rasterizer clips at it.
        (mass >= f64::from(ray.near)).then_some(Hit {
            instance,
            primitive: self.triangle_ids[slot],
            t,
            mass,
            barycentrics,
            normal,
        })
    }

    /// Bytes used by the BVH nodes, primitive indices and triangle data.
    pub fn memory_bytes(&self) -> usize {
        self.bvh.nodes.len() * size_of::<CwBvhNode>()
            + self.bvh.primitive_indices.len() * 4
            + self.triangles.len() * size_of::<[Vec3A; 3]>()
            + self.triangle_ids.len() * 4
    }
}

/// The node test of an any-hit traversal: the ray's child hits until `found` is set, then none,
/// so that the traversal only drains its stack.
fn until_found<'a>(
    found: &'a Cell<bool>,
    box_ray: &'a obvhs::ray::Ray,
    oct: u32,
) -> impl FnMut(&CwBvhNode) -> u32 + 'a {
    move |node| {
        if found.get() {
            0
        } else {
            intersect_node(node, box_ray, oct)
        }
    }
}

struct InstanceEntry {
    blas: usize,
    transform: InstanceTransform,
    /// The BLAS's frame: local rays test in its coordinates, from the point nearest its centre.
    frame: Frame,
}

impl InstanceEntry {
    /// The world ray carried into instance space by the inverse sandwich (docs/math.md, Instances).
    /// Its `f32` tests run in the BLAS's frame, from the point of the ray nearest the mesh's
    /// centre.
    #[inline(always)]
    fn local_ray(&self, world: &WorldRay) -> PreparedRay {
        let origin = self.transform.local_from_world_point(world.origin);
        self.local_ray_from(origin, world.direction, world.near)
    }

    /// [`InstanceEntry::local_ray`] of a ray from `local_origin` (its origin already in instance
    /// space, shared by a packet's rays) along the world `direction`.
    #[inline(always)]
    fn local_ray_from(&self, local_origin: DVec3, direction: DVec3, near: f32) -> PreparedRay {
        PreparedRay::towards(
            local_origin,
            self.transform.local_from_world_vector(direction),
            near,
            &self.frame,
        )
    }
}

/// The whole scene's two-level acceleration structure.
pub struct Accel {
    blases: Vec<Blas>,
    instances: Vec<InstanceEntry>,
    tlas: CwBvh,
}

impl Accel {
    /// Builds one BLAS per mesh and the TLAS over the instances' world bounds.
    pub fn build(scene: &Scene, settings: BuildSettings) -> Self {
        use rayon::prelude::*;
        let blases: Vec<Blas> = scene
            .meshes
            .par_iter()
            .map(|mesh| Blas::build(mesh, settings))
            .collect();
        Self::over(scene, blases, settings)
    }

    /// [`Accel::build`] of `scene` at another frame, where only the meshes `changed` differ from
    /// those `self` was built of (with the same `settings`): their BLASes are built again, the
    /// others kept (a BLAS is a function of its mesh: the same bytes as a whole build), and the
    /// TLAS built over the instances as they are now.
    pub fn rebuild(self, scene: &Scene, settings: BuildSettings, changed: &[usize]) -> Self {
        use rayon::prelude::*;
        let blases: Vec<Blas> = (self.blases.into_par_iter().enumerate())
            .map(|(m, blas)| {
                if changed.contains(&m) {
                    Blas::build(&scene.meshes[m], settings)
                } else {
                    blas
                }
            })
            .collect();
        Self::over(scene, blases, settings)
    }

    /// The structure of `blases` (one per mesh of `scene`) and the TLAS over its instances.
    fn over(scene: &Scene, blases: Vec<Blas>, settings: BuildSettings) -> Self {
        let instances = scene
            .instances
            .iter()
            .map(|inst| InstanceEntry {
                blas: inst.mesh,
                transform: inst.transform,
                frame: blases[inst.mesh].frame,
            })
            .collect();
        let bounds: Vec<Aabb> = scene
            .instances
            .iter()
            .map(|inst| world_bounds(blases[inst.mesh].bounds, &inst.transform))
            .collect();
        let tlas = build_bvh(&PrimitiveBoxes::of(&bounds), settings);
        Self {
            blases,
            instances,
            tlas,
        }
    }

    /// One line per mesh that had triangles left out of its BVH.
    pub fn warnings(&self, scene: &Scene) -> Vec<String> {
        self.blases
            .iter()
            .zip(&scene.meshes)
            .filter(|(b, _)| b.duplicates > 0)
            .map(|(b, mesh)| {
                format!(
                    "mesh '{}': {} duplicate triangle(s) left out of the BVH (each is drawn once)",
                    mesh.name, b.duplicates
                )
            })
            .collect()
    }

    /// The closest hit along a world ray with `t ≥ world.near`, or `None`.
    ///
    /// The TLAS is traversed with the world ray; at each instance leaf the ray is carried into
    /// instance space by the inverse sandwich (same `t`) and that instance's BLAS is traversed.
    pub fn intersect(&self, world: &WorldRay) -> Option<Hit> {
        let mut best = None;
        let mut box_ray = PreparedRay::new(world.origin, world.direction, world.near).ray;
        let oct = octant_inv4(box_ray.direction);
        let (mut tlas_stack, mut blas_stack) = (TraversalStack::new(), TraversalStack::new());
        let t_max = Cell::new(f32::INFINITY);
        traverse(
            &self.tlas,
            oct,
            &mut tlas_stack,
            |node| {
                box_ray.tmax = t_max.get();
                intersect_node(node, &box_ray, oct)
            },
            |slot| {
                let instance = self.tlas.primitive_indices[slot];
                let entry = &self.instances[instance as usize];
                self.blases[entry.blas].closest_hit(
                    &entry.local_ray(world),
                    instance,
                    &mut best,
                    &mut blas_stack,
                );
                t_max.set(cull_bounds(best).0);
            },
        );
        best
    }

    /// Whether anything lies on the world ray with `t` in `[world.near, t_max]` (any-hit traversal:
    /// the first hit found ends the search).
    pub fn occluded(&self, world: &WorldRay, t_max: f32) -> bool {
        self.blocked(world, t_max, |_, _, _| true)
    }

    /// Any-hit traversal along the world ray: `blocks(instance, primitive, t)` is asked of the
    /// triangles hit with `t` in `[world.near, t_max]`, in traversal order (not by distance),
    /// until one answers yes; whether one did.
    pub fn blocked(
        &self,
        world: &WorldRay,
        t_max: f32,
        mut blocks: impl FnMut(u32, u32, f32) -> bool,
    ) -> bool {
        let mut box_ray = PreparedRay::new(world.origin, world.direction, world.near).ray;
        box_ray.tmax = t_max;
        let oct = octant_inv4(box_ray.direction);
        let (mut tlas_stack, mut blas_stack) = (TraversalStack::new(), TraversalStack::new());
        let found = Cell::new(false);
        traverse(
            &self.tlas,
            oct,
            &mut tlas_stack,
            until_found(&found, &box_ray, oct),
            |slot| {
                if !found.get() {
                    let instance = self.tlas.primitive_indices[slot];
                    let entry = &self.instances[instance as usize];
                    let local = entry.local_ray(world);
                    let mut in_instance = |primitive, t| blocks(instance, primitive, t);
                    found.set(self.blases[entry.blas].any_hit(
                        &local,
                        t_max,
                        &mut blas_stack,
                        &mut in_instance,
                    ));
                }
            },
        );
        found.get()
    }

    /// The reference answer: every triangle of every instance, no BVH. For tests.
    pub fn intersect_brute_force(&self, world: &WorldRay) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for (index, entry) in self.instances.iter().enumerate() {
            let local = entry.local_ray(world);
            let blas = &self.blases[entry.blas];
            for (slot, tri) in blas.triangles.iter().enumerate() {
                let t_max = cull_bounds(best).1;
                if let Some(hit) = blas.hit(&local, tri, slot, index as u32, t_max) {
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
}

/// Conservative world bounds of an instance: the 8 transformed corners of the mesh's local box,
/// computed in `f64` and widened by a relative margin before rounding to `f32`.
fn world_bounds((lo, hi): (DVec3, DVec3), transform: &InstanceTransform) -> Aabb {
    let (min, max) = transform.world_from_local_box(lo, hi);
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
