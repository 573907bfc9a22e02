//! Coherent primary rays: all rays of a small pixel block share the eye, so the block traverses the
//! BVH once. A box is skipped when it lies outside the block's frustum, behind the near plane, or
//! (projected onto the image) covers only pixels whose rays already hit something nearer than the
//! box's least mass — the mass being the ray parameter. At a leaf each triangle is tested only
//! against the rays whose pixel centres fall in its projected bounding box. Every ray/triangle test
//! is the single-ray watertight test, so the hits are the same as single-ray traversal's.

use super::{triangle::PreparedRay, Accel, Blas, Hit, InstanceEntry};
use crate::camera::Camera;
use crate::film::Tile;
use crate::transform::InstanceTransform;
use glam::{DVec2, DVec3};
use obvhs::cwbvh::{node::CwBvhNode, CwBvh};
use std::cell::Cell;

/// Pixels on a side of a packet (a render tile is split into packets).
pub const PACKET: u32 = 16;

/// Relative slack on mass comparisons (the tabulated affine maps carry ~1e-16 of rounding; the
/// watertight test's `f32` distances ~1e-7).
const MASS_SLACK: f64 = 1e-6;

/// An affine function `f(x) = n·x + c` of a point.
#[derive(Clone, Copy, Debug)]
struct Affine {
    n: DVec3,
    c: f64,
}

impl Affine {
    fn at(&self, x: DVec3) -> f64 {
        self.n.dot(x) + self.c
    }

    /// The smallest (`largest = false`) or largest value over each box of `boxes`.
    #[inline(always)]
    fn extreme_over(&self, boxes: &ChildBoxes, largest: bool) -> [f64; 8] {
        let mut values = [self.c; 8];
        for k in 0..3 {
            let corner = if (self.n[k] >= 0.0) == largest {
                &boxes.hi[k]
            } else {
                &boxes.lo[k]
            };
            for (value, x) in values.iter_mut().zip(corner) {
                *value += self.n[k] * x;
            }
        }
        values
    }

    /// The same function of a BLAS frame's coordinates `x` (instance space `x + shift`):
    /// `f(T + q (S ⊙ (M (x + shift) M)) q*)`.
    fn to_frame(self, t: &InstanceTransform, shift: DVec3) -> Self {
        let local = Self {
            n: t.local_from_world_covector(self.n),
            c: self.at(t.translation),
        };
        Self {
            n: local.n,
            c: local.at(shift),
        }
    }
}

/// A packet's culling functions in one space: four frustum planes (inside ≥ 0), the mass, and the
/// raster offsets from the packet's centre times the mass (affine, so that raster
/// `x = centre.x + offset_x/mass`; offsets rather than raster coordinates keep the divisions'
/// values small).
#[derive(Clone, Copy, Debug)]
struct Bounds {
    planes: [Affine; 4],
    mass: Affine,
    offset_x: Affine,
    offset_y: Affine,
    /// The packet's centre in raster coordinates.
    centre: DVec2,
    /// The camera's near plane in mass ([`Camera::near_mass`]).
    near: f32,
}

/// Pixel centres `k + 1/2` nearer than this to a projected bound count as covered: a margin over the
/// rounding of the bounds' `f64` arithmetic.
const PIXEL_PAD: f64 = 1e-3;

/// The range `first..=last` of pixel indices in `start..end` whose centres lie in `[lo, hi]`
/// (padded by `PIXEL_PAD`), as `f64`; empty when `first > last`.
#[inline(always)]
fn pixel_range(lo: f64, hi: f64, start: u32, end: u32) -> (f64, f64) {
    let first = (lo - PIXEL_PAD - 0.5).ceil().max(f64::from(start));
    let last = (hi + PIXEL_PAD - 0.5).floor().min(f64::from(end) - 1.0);
    (first, last)
}

/// The pixel rectangle of column range `(i0, i1)` and row range `(j0, j1)` (as from
/// [`pixel_range`]), or `None` if either is empty.
fn pixel_rect((i0, i1): (f64, f64), (j0, j1): (f64, f64)) -> Option<Tile> {
    (i0 <= i1 && j0 <= j1).then(|| Tile {
        x0: i0 as u32,
        y0: j0 as u32,
        x1: i1 as u32 + 1,
        y1: j1 as u32 + 1,
    })
}

impl Bounds {
    /// The culling functions of a pixel block in world space.
    fn new(camera: &Camera, tile: Tile) -> Self {
        // Corner rays through the outermost pixel centres, pushed out by 1/64 pixel.
        let margin = 0.5 - 1.0 / 64.0;
        let (x0, y0) = (f64::from(tile.x0) + margin, f64::from(tile.y0) + margin);
        let (x1, y1) = (f64::from(tile.x1) - margin, f64::from(tile.y1) - margin);
        let corners =
            [(x0, y0), (x1, y0), (x1, y1), (x0, y1)].map(|(x, y)| camera.ray_direction(x, y));
        let centre = DVec2::new((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let centre_ray = camera.ray_direction(centre.x, centre.y);
        let eye = camera.position;
        let planes = std::array::from_fn(|k| {
            let n = corners[k].cross(corners[(k + 1) % 4]);
            let n = if n.dot(centre_ray) < 0.0 { -n } else { n }.normalize();
            Affine { n, c: -n.dot(eye) }
        });
        // Tabulate the forward sandwich's mass and raster offset·mass at E + 2N and its neighbours
        // along the axes (all of mass ≥ sinθ); both are affine in the point.
        let at = |p: DVec3| {
            let mp = camera.project(p);
            let (rx, ry) = camera.raster_from_mass_point(mp).unwrap_or_default();
            DVec3::new(
                mp.mass,
                (rx - centre.x) * mp.mass,
                (ry - centre.y) * mp.mass,
            )
        };
        let base = eye + 2.0 * camera.view_normal();
        let origin = at(base);
        let rows = [DVec3::X, DVec3::Y, DVec3::Z].map(|axis| at(base + axis) - origin);
        let affine = |k: usize| {
            let n = DVec3::new(rows[0][k], rows[1][k], rows[2][k]);
            Affine {
                n,
                c: origin[k] - n.dot(base),
            }
        };
        Self {
            planes,
            mass: affine(0),
            offset_x: affine(1),
            offset_y: affine(2),
            centre,
            near: camera.near_mass(),
        }
    }

    /// The same functions of the coordinates of a BLAS frame whose origin is `shift` in the space
    /// of the instance placed by `t`.
    #[inline(always)]
    fn to_frame(self, t: &InstanceTransform, shift: DVec3) -> Self {
        Self {
            planes: self.planes.map(|p| p.to_frame(t, shift)),
            mass: self.mass.to_frame(t, shift),
            offset_x: self.offset_x.to_frame(t, shift),
            offset_y: self.offset_y.to_frame(t, shift),
            centre: self.centre,
            near: self.near,
        }
    }

    /// The pixels of `tile` whose centre rays may meet the convex hull of `points`: the rectangle
    /// their projections span (padded by `PIXEL_PAD`); the whole tile when a point is not in front
    /// of the near plane (it has no projection); `None` when no pixel can.
    #[inline(always)]
    fn covered_pixels(&self, points: &[DVec3], tile: Tile) -> Option<Tile> {
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        for &p in points {
            let m = self.mass.at(p);
            if !(m > f64::from(self.near)) {
                return Some(tile);
            }
            let offset = DVec2::new(self.offset_x.at(p), self.offset_y.at(p)) / m;
            (lo, hi) = (lo.min(offset), hi.max(offset));
        }
        let (lo, hi) = (lo + self.centre, hi + self.centre);
        pixel_rect(
            pixel_range(lo.x, hi.x, tile.x0, tile.x1),
            pixel_range(lo.y, hi.y, tile.y0, tile.y1),
        )
    }

    /// The children of `node` that may hold a hit for a pixel centre of `tile`, with their least
    /// masses and the pixels they may cover. A child in front of the near plane covers the pixel
    /// centres in the quotient of its offset and mass intervals (a conservative bound on its
    /// projection); one reaching behind it is kept, covering the whole tile, if it is not wholly
    /// behind and meets the frustum.
    #[inline(always)]
    fn children_in_view(&self, node: &CwBvhNode, tile: Tile) -> ChildrenInView {
        let boxes = ChildBoxes::of(node);
        let min_mass = self.mass.extreme_over(&boxes, false);
        let max_mass = self.mass.extreme_over(&boxes, true);
        let offsets = [
            self.offset_x.extreme_over(&boxes, false),
            self.offset_x.extreme_over(&boxes, true),
            self.offset_y.extreme_over(&boxes, false),
            self.offset_y.extreme_over(&boxes, true),
        ];
        let near = f64::from(self.near);
        let mut view = ChildrenInView {
            min_mass,
            pixels: [Tile::default(); 8],
            in_view: 0,
        };
        // The pixel ranges of all eight children at once, as straight-line lane arithmetic (it
        // vectorizes); lanes of children not wholly in front of the near plane are computed but
        // unused. One reciprocal per mass bound instead of eight divisions: its rounding is far
        // inside `PIXEL_PAD`.
        let inverse_min = min_mass.map(|m| 1.0 / m);
        let inverse_max = max_mass.map(|m| 1.0 / m);
        let range = |lo: &[f64; 8], hi: &[f64; 8], centre: f64, start: u32, end: u32| {
            let (mut first, mut last) = ([0.0; 8], [0.0; 8]);
            for c in 0..8 {
                let low = smaller(lo[c] * inverse_min[c], lo[c] * inverse_max[c]);
                let high = larger(hi[c] * inverse_min[c], hi[c] * inverse_max[c]);
                (first[c], last[c]) = pixel_range(centre + low, centre + high, start, end);
            }
            (first, last)
        };
        let columns = range(&offsets[0], &offsets[1], self.centre.x, tile.x0, tile.x1);
        let rows = range(&offsets[2], &offsets[3], self.centre.y, tile.y0, tile.y1);
        let mut straddling = 0u32;
        for c in (0..8).filter(|&c| !node.is_child_empty(c)) {
            if min_mass[c] > near {
                let pixels = pixel_rect((columns.0[c], columns.1[c]), (rows.0[c], rows.1[c]));
                if let Some(pixels) = pixels {
                    view.in_view |= 1 << c;
                    view.pixels[c] = pixels;
                }
            } else if !(max_mass[c] < near * (1.0 - MASS_SLACK)) {
                straddling |= 1 << c;
            }
        }
        if straddling != 0 {
            for plane in &self.planes {
                let farthest = plane.extreme_over(&boxes, true);
                for (c, value) in farthest.iter().enumerate() {
                    if *value < 0.0 {
                        straddling &= !(1 << c);
                    }
                }
            }
            for c in 0..8 {
                if straddling & (1 << c) != 0 {
                    view.pixels[c] = tile;
                }
            }
            view.in_view |= straddling;
        }
        view
    }
}

/// The outcome of [`Bounds::children_in_view`].
struct ChildrenInView {
    min_mass: [f64; 8],
    /// The pixels each child in view may cover.
    pixels: [Tile; 8],
    /// Bit `c` set for each child in view.
    in_view: u32,
}

impl ChildrenInView {
    /// The children in view, in slot order.
    fn children(&self) -> impl Iterator<Item = usize> {
        let mut bits = self.in_view;
        std::iter::from_fn(move || {
            (bits != 0).then(|| {
                let child = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                child
            })
        })
    }

    /// Whether child `c` may hold a hit nearer than the current hits of the rays it covers. A box
    /// nearer than every current hit cannot be occluded; one farther than all is; in between, the
    /// current hits of the pixels it covers decide.
    #[inline(always)]
    fn may_hit(&self, c: usize, packet: &Packet) -> bool {
        let min_mass = self.min_mass[c];
        let occluded = |farthest_t: f64| min_mass > farthest_t * (1.0 + MASS_SLACK);
        min_mass <= packet.nearest_t
            || (!occluded(packet.farthest_t) && !occluded(packet.max_t_in(self.pixels[c])))
    }
}

/// Rays in a packet at most.
const MAX_RAYS: usize = (PACKET * PACKET) as usize;

/// The rays of one packet: its pixel block and their current closest hits.
struct Packet {
    tile: Tile,
    /// Each ray's closest hit so far, valid where `has_hit` is set (the rest keep stale values:
    /// nothing is cleared but the flags).
    best: [Hit; MAX_RAYS],
    has_hit: [bool; MAX_RAYS],
    /// `best`'s box culling distances ([`Hit::box_t_max`]) in `f64`, infinite for a ray without a
    /// hit.
    best_t: [f64; MAX_RAYS],
    /// The least current hit distance over the packet (infinite while no ray has a hit).
    nearest_t: f64,
    /// The largest current hit distance over the packet (infinite while a ray has none), valid
    /// unless `farthest_t_stale`.
    farthest_t: f64,
    farthest_t_stale: bool,
    /// Rays without a hit yet.
    misses: usize,
}

/// The larger of two values (plain comparisons vectorize; `f64::max`'s NaN handling does not).
#[inline(always)]
fn larger(a: f64, b: f64) -> f64 {
    if b > a {
        b
    } else {
        a
    }
}

/// The smaller of two values, as [`larger`].
#[inline(always)]
fn smaller(a: f64, b: f64) -> f64 {
    if b < a {
        b
    } else {
        a
    }
}

impl Packet {
    fn new() -> Self {
        Self {
            tile: Tile::default(),
            best: [Hit::default(); MAX_RAYS],
            has_hit: [false; MAX_RAYS],
            best_t: [f64::INFINITY; MAX_RAYS],
            nearest_t: f64::INFINITY,
            farthest_t: f64::INFINITY,
            farthest_t_stale: false,
            misses: 0,
        }
    }

    /// Starts the packet of the camera rays through the pixel centres of `tile`.
    fn reset(&mut self, tile: Tile) {
        self.tile = tile;
        let rays = tile.pixel_count();
        self.has_hit[..rays].fill(false);
        self.best_t[..rays].fill(f64::INFINITY);
        self.nearest_t = f64::INFINITY;
        self.farthest_t = f64::INFINITY;
        self.farthest_t_stale = false;
        self.misses = rays;
    }

    fn len(&self) -> usize {
        self.tile.pixel_count()
    }

    /// Ray `k`'s closest hit.
    fn hit(&self, k: usize) -> Option<&Hit> {
        self.has_hit[k].then(|| &self.best[k])
    }

    /// Index of pixel `(i, j)` in the packet.
    fn index(&self, i: u32, j: u32) -> usize {
        (j - self.tile.y0) as usize * (self.tile.x1 - self.tile.x0) as usize
            + (i - self.tile.x0) as usize
    }

    /// Makes `hit` ray `k`'s closest hit if it comes before the current one.
    #[inline(always)]
    fn offer(&mut self, k: usize, hit: Hit) {
        if !self.has_hit[k] || hit.is_before(&self.best[k]) {
            let previous = self.best_t[k];
            self.best[k] = hit;
            self.has_hit[k] = true;
            self.best_t[k] = f64::from(hit.box_t_max());
            self.nearest_t = self.nearest_t.min(self.best_t[k]);
            if previous == f64::INFINITY {
                self.misses -= 1;
                self.farthest_t_stale |= self.misses == 0;
            } else {
                self.farthest_t_stale |= previous >= self.farthest_t;
            }
        }
    }

    /// Recomputes `farthest_t` if the ray that held it (or the last ray without a hit) improved.
    #[inline(always)]
    fn refresh_farthest_t(&mut self) {
        if self.farthest_t_stale {
            self.farthest_t = self.best_t[..self.len()].iter().copied().fold(0.0, larger);
            self.farthest_t_stale = false;
        }
    }

    /// The largest current hit distance over the rays of a pixel rectangle (infinite while one of
    /// them has no hit).
    #[inline(always)]
    fn max_t_in(&self, pixels: Tile) -> f64 {
        let width = (pixels.x1 - pixels.x0) as usize;
        (pixels.y0..pixels.y1)
            .flat_map(|j| {
                let start = self.index(pixels.x0, j);
                &self.best_t[start..start + width]
            })
            .copied()
            .fold(0.0, larger)
    }
}

/// The packet's rays carried into the space of the instance being visited, made on first use:
/// a stamp per ray tells whether its entry belongs to the current visit, so nothing is cleared.
struct LocalRays {
    rays: [Option<PreparedRay>; MAX_RAYS],
    stamps: [u64; MAX_RAYS],
    visit: u64,
    /// The eye in the visited instance's space, shared by the packet's rays.
    origin: DVec3,
}

impl LocalRays {
    fn new() -> Self {
        Self {
            rays: [None; MAX_RAYS],
            stamps: [0; MAX_RAYS],
            visit: 0,
            origin: DVec3::ZERO,
        }
    }

    /// Starts the visit of an instance in whose space the eye is at `origin`.
    fn next_instance(&mut self, origin: DVec3) {
        self.visit += 1;
        self.origin = origin;
    }

    /// Ray `k` in the visited instance's space, `make(origin)` on its first use there.
    #[inline(always)]
    fn get(&mut self, k: usize, make: impl FnOnce(DVec3) -> PreparedRay) -> &PreparedRay {
        if self.stamps[k] != self.visit || self.rays[k].is_none() {
            self.rays[k] = Some(make(self.origin));
            self.stamps[k] = self.visit;
        }
        // (Not `get_or_insert_with`: the compiler leaves it out of line, compiled for the
        // baseline rather than the kernel's instruction set.)
        self.rays[k].as_ref().expect("made above")
    }
}

/// Everything a worker reuses from packet to packet.
struct Scratch {
    packet: Packet,
    local_rays: LocalRays,
    tlas_stack: Vec<usize>,
    blas_stack: Vec<usize>,
}

/// The eight child boxes of a CwBvh node in `f64`, axis by axis (so that the tests below run on
/// all eight at once), each widened by one quantum per side. The `f64` decoding `p + e·q` is exact,
/// and the quantum covers the `f32` rounding of the builder's quantization.
struct ChildBoxes {
    lo: [[f64; 8]; 3],
    hi: [[f64; 8]; 3],
}

impl ChildBoxes {
    #[inline(always)]
    fn of(node: &CwBvhNode) -> Self {
        let quantum = node.compute_extent();
        let planes = [
            (&node.child_min_x, &node.child_max_x),
            (&node.child_min_y, &node.child_max_y),
            (&node.child_min_z, &node.child_max_z),
        ];
        let (mut lo, mut hi) = ([[0.0; 8]; 3], [[0.0; 8]; 3]);
        for (k, (min, max)) in planes.into_iter().enumerate() {
            let (p, e) = (f64::from(node.p[k]), f64::from(quantum[k]));
            for c in 0..8 {
                lo[k][c] = p + e * (f64::from(min[c]) - 1.0);
                hi[k][c] = p + e * (f64::from(max[c]) + 1.0);
            }
        }
        Self { lo, hi }
    }
}

/// Visits the CwBvh under `bounds` for the packet's rays: `leaf(packet, first_slot, count, pixels)`
/// is called for every leaf whose box may hold a hit nearer than the current hits of the rays it
/// covers (those of `pixels`); nearer children (by least mass) are visited first.
#[inline(always)]
fn traverse(
    bvh: &CwBvh,
    bounds: &Bounds,
    packet: &mut Packet,
    stack: &mut Vec<usize>,
    mut leaf: impl FnMut(&mut Packet, usize, usize, Tile),
) {
    if bvh.nodes.is_empty() {
        return;
    }
    stack.clear();
    stack.push(0);
    while let Some(index) = stack.pop() {
        let node = &bvh.nodes[index];
        let mut children = [(0.0, 0usize); 8];
        let mut count = 0;
        let view = bounds.children_in_view(node, packet.tile);
        for child in view.children().filter(|&c| view.may_hit(c, packet)) {
            children[count] = (view.min_mass[child], child);
            count += 1;
        }
        let children = &mut children[..count];
        children.sort_unstable_by(|a, b| b.0.total_cmp(&a.0));
        // Farthest first onto the stack; leaves are handled nearest first right away.
        for &(_, child) in children.iter().filter(|(_, c)| !node.is_leaf(*c)) {
            stack.push(node.child_node_index(child) as usize);
        }
        for &(_, child) in children.iter().rev().filter(|(_, c)| node.is_leaf(*c)) {
            let (first, count) = node.child_primitives(child);
            leaf(packet, first as usize, count as usize, view.pixels[child]);
        }
    }
}

/// The closest hits of one packet's rays, given by [`Accel::trace_primary`].
pub struct PacketHits<'a> {
    packet: &'a Packet,
}

impl PacketHits<'_> {
    /// The packet's pixels.
    pub fn tile(&self) -> Tile {
        self.packet.tile
    }

    /// Whether any ray hit something.
    pub fn any(&self) -> bool {
        self.packet.misses < self.packet.len()
    }

    /// Each pixel `(i, j)` of the packet, row by row, with its ray's closest hit.
    pub fn iter(&self) -> impl Iterator<Item = (u32, u32, Option<&Hit>)> {
        let packet = self.packet;
        (packet.tile.pixels().enumerate()).map(|(k, (i, j))| (i, j, packet.hit(k)))
    }
}

thread_local! {
    /// Each worker thread's [`Scratch`], made on its first packet.
    static SCRATCH: Cell<Option<Box<Scratch>>> = const { Cell::new(None) };
}

impl Accel {
    /// Calls `each` with the closest hits of the camera's primary rays through the centres of the
    /// pixels of `tile`, one `PacketHits` per packet of up to `PACKET × PACKET` rays traced
    /// together, compiled for the CPU ([`crate::cpu::dispatch`]). Each hit equals
    /// [`Accel::intersect`] on its ray.
    pub fn trace_primary(&self, camera: &Camera, tile: Tile, mut each: impl FnMut(PacketHits)) {
        let mut scratch = SCRATCH.take().unwrap_or_else(|| {
            Box::new(Scratch {
                packet: Packet::new(),
                local_rays: LocalRays::new(),
                tlas_stack: Vec::new(),
                blas_stack: Vec::new(),
            })
        });
        crate::cpu::dispatch(
            #[inline(always)]
            || {
                for py in (tile.y0..tile.y1).step_by(PACKET as usize) {
                    for px in (tile.x0..tile.x1).step_by(PACKET as usize) {
                        let block = Tile {
                            x0: px,
                            y0: py,
                            x1: (px + PACKET).min(tile.x1),
                            y1: (py + PACKET).min(tile.y1),
                        };
                        self.trace_packet(camera, block, &mut scratch);
                        each(PacketHits {
                            packet: &scratch.packet,
                        });
                    }
                }
            },
        );
        SCRATCH.set(Some(scratch));
    }

    #[inline(always)]
    fn trace_packet(&self, camera: &Camera, block: Tile, scratch: &mut Scratch) {
        let Scratch {
            packet,
            local_rays,
            tlas_stack,
            blas_stack,
        } = scratch;
        packet.reset(block);
        let bounds = Bounds::new(camera, block);
        traverse(
            &self.tlas,
            &bounds,
            packet,
            tlas_stack,
            #[inline(always)]
            |packet, first, count, _| {
                for slot in first..first + count {
                    let instance = self.tlas.primitive_indices[slot];
                    let entry = &self.instances[instance as usize];
                    let local = bounds.to_frame(&entry.transform, entry.frame.shift);
                    local_rays
                        .next_instance(entry.transform.local_from_world_point(camera.position));
                    let blas = &self.blases[entry.blas];
                    traverse(
                        &blas.bvh,
                        &local,
                        packet,
                        blas_stack,
                        #[inline(always)]
                        |packet, first, count, pixels| {
                            for slot in first..first + count {
                                let triangle = TriangleRef {
                                    blas,
                                    slot,
                                    instance,
                                    entry,
                                };
                                test_triangle(camera, triangle, &local, pixels, packet, local_rays);
                            }
                            packet.refresh_farthest_t();
                        },
                    );
                }
            },
        );
    }
}

/// One BLAS triangle of one instance.
struct TriangleRef<'a> {
    blas: &'a Blas,
    slot: usize,
    instance: u32,
    entry: &'a InstanceEntry,
}

/// Tests one BLAS triangle of a leaf covering `leaf_pixels` against the packet's rays there whose
/// pixel centres lie in its projected bounding box (the triangle's own box is skipped when the leaf
/// covers a single pixel).
#[inline(always)]
fn test_triangle(
    camera: &Camera,
    triangle: TriangleRef,
    bounds: &Bounds,
    leaf_pixels: Tile,
    packet: &mut Packet,
    local_rays: &mut LocalRays,
) {
    let TriangleRef {
        blas,
        slot,
        instance,
        entry,
    } = triangle;
    let vertices = &blas.triangles[slot];
    let pixels = if leaf_pixels.pixel_count() == 1 {
        leaf_pixels
    } else {
        let Some(pixels) = bounds.covered_pixels(&vertices.map(|v| v.as_dvec3()), leaf_pixels)
        else {
            return;
        };
        pixels
    };
    for (i, j) in pixels.pixels() {
        let k = packet.index(i, j);
        let ray = local_rays.get(
            k,
            #[inline(always)]
            |origin| entry.local_ray_from(origin, camera.pixel_ray_direction(i, j), bounds.near),
        );
        let t_max = packet.hit(k).map_or(f32::INFINITY, Hit::triangle_t_max);
        if let Some(hit) = blas.hit(ray, vertices, slot, instance, t_max) {
            packet.offer(k, hit);
        }
    }
}
