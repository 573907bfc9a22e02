//! Coherent primary rays: all rays of a small pixel block share the eye, so the block traverses the
//! BVH once. A box is skipped when it lies outside the block's frustum, behind the near plane, or
//! (projected onto the image) covers only pixels whose rays already hit something nearer than the
//! box's least mass — the mass being the ray parameter. At a leaf each triangle is tested only
//! against the rays whose pixel centres fall in its projected bounding box. Every ray/triangle test
//! is the single-ray watertight test, so the hits are the same as single-ray traversal's.

use super::{triangle::PreparedRay, Accel, Blas, Hit, InstanceEntry, WorldRay, NEAR_MASS};
use crate::camera::Camera;
use crate::film::Tile;
use crate::transform::{box_corners, InstanceTransform};
use glam::{DVec2, DVec3};
use obvhs::cwbvh::CwBvh;
use std::cell::RefCell;

/// Pixels on a side of a packet (a render tile is split into packets).
pub const PACKET: u32 = 8;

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

    /// The smallest and largest values over a box.
    fn range(&self, lo: DVec3, hi: DVec3) -> (f64, f64) {
        let upper = DVec3::select(self.n.cmpge(DVec3::ZERO), hi, lo);
        let lower = DVec3::select(self.n.cmpge(DVec3::ZERO), lo, hi);
        (self.at(lower), self.at(upper))
    }

    /// The same function of instance-local points: `f(T + q (S ⊙ x) q*)`.
    fn to_local(self, t: &InstanceTransform) -> Self {
        Self {
            n: t.scale * t.rotation.rotate_inverse(self.n),
            c: self.at(t.translation),
        }
    }
}

/// A packet's culling functions in one space: four frustum planes (inside ≥ 0), the mass, and the
/// raster coordinates times the mass (affine, so raster `x = raster_x/mass`).
#[derive(Clone, Copy, Debug)]
struct Bounds {
    planes: [Affine; 4],
    mass: Affine,
    raster_x: Affine,
    raster_y: Affine,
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
        let centre = camera.ray_direction((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let eye = camera.position;
        let planes = std::array::from_fn(|k| {
            let n = corners[k].cross(corners[(k + 1) % 4]);
            let n = if n.dot(centre) < 0.0 { -n } else { n }.normalize();
            Affine { n, c: -n.dot(eye) }
        });
        // Tabulate the forward sandwich's mass and raster·mass at E + 2N and its neighbours along
        // the axes (all of mass ≥ sinθ); both are affine in the point.
        let at = |p: DVec3| {
            let mp = camera.project(p);
            let (rx, ry) = camera.raster_from_mass_point(mp).unwrap_or_default();
            DVec3::new(mp.mass, rx * mp.mass, ry * mp.mass)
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
            raster_x: affine(1),
            raster_y: affine(2),
        }
    }

    fn to_local(&self, t: &InstanceTransform) -> Self {
        Self {
            planes: self.planes.map(|p| p.to_local(t)),
            mass: self.mass.to_local(t),
            raster_x: self.raster_x.to_local(t),
            raster_y: self.raster_y.to_local(t),
        }
    }

    /// The pixels of `tile` whose centre rays may meet the convex hull of `points`: the rectangle
    /// their projections span (padded by 1/1000 pixel); the whole tile when a point is not in
    /// front of the near plane (it has no projection); `None` when no pixel can.
    fn covered_pixels(&self, points: &[DVec3], tile: Tile) -> Option<Tile> {
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        for &p in points {
            let m = self.mass.at(p);
            if !(m > f64::from(NEAR_MASS)) {
                return Some(tile);
            }
            let raster = DVec2::new(self.raster_x.at(p), self.raster_y.at(p)) / m;
            (lo, hi) = (lo.min(raster), hi.max(raster));
        }
        let pad = 1e-3;
        let first = |v: f64, start: u32| (v - pad - 0.5).ceil().max(f64::from(start));
        let last = |v: f64, end: u32| (v + pad - 0.5).floor().min(f64::from(end) - 1.0);
        let (i0, i1) = (first(lo.x, tile.x0), last(hi.x, tile.x1));
        let (j0, j1) = (first(lo.y, tile.y0), last(hi.y, tile.y1));
        (i0 <= i1 && j0 <= j1).then(|| Tile {
            x0: i0 as u32,
            y0: j0 as u32,
            x1: i1 as u32 + 1,
            y1: j1 as u32 + 1,
        })
    }

    /// The least mass of a box, if it may hold a hit nearer than the current hits of the rays it
    /// covers: `nearest_t` is the least current hit distance of the packet (a box in front of it
    /// cannot be occluded), `max_t_in` the largest over a pixel rectangle.
    fn box_may_hit(
        &self,
        lo: DVec3,
        hi: DVec3,
        tile: Tile,
        nearest_t: f64,
        max_t_in: impl Fn(Tile) -> f64,
    ) -> Option<f64> {
        let (min_mass, max_mass) = self.mass.range(lo, hi);
        let outside = self.planes.iter().any(|p| p.range(lo, hi).1 < 0.0);
        if max_mass < f64::from(NEAR_MASS) * (1.0 - MASS_SLACK) || outside {
            return None;
        }
        if min_mass <= nearest_t {
            return Some(min_mass);
        }
        let pixels = self.covered_pixels(&box_corners(lo, hi), tile)?;
        (min_mass <= max_t_in(pixels) * (1.0 + MASS_SLACK)).then_some(min_mass)
    }
}

/// The rays of one packet: its pixel block, their world directions and current closest hits.
struct Packet {
    tile: Tile,
    origin: DVec3,
    directions: Vec<DVec3>,
    best: Vec<Option<Hit>>,
    /// The least current hit distance over the packet (infinite while a ray has none).
    nearest_t: f64,
}

impl Packet {
    /// Index of pixel `(i, j)` in the packet.
    fn index(&self, i: u32, j: u32) -> usize {
        (j - self.tile.y0) as usize * (self.tile.x1 - self.tile.x0) as usize
            + (i - self.tile.x0) as usize
    }

    fn update_nearest_t(&mut self) {
        self.nearest_t = self
            .best
            .iter()
            .map(|h| h.map_or(f64::INFINITY, |h| f64::from(h.t)))
            .fold(f64::INFINITY, f64::min);
    }

    /// The largest current hit distance over the rays of a pixel rectangle (infinite while one of
    /// them has no hit).
    fn max_t_in(&self, pixels: Tile) -> f64 {
        pixels
            .pixels()
            .map(|(i, j)| self.best[self.index(i, j)].map_or(f64::INFINITY, |h| f64::from(h.t)))
            .fold(0.0, f64::max)
    }
}

/// The packet's rays carried into the space of the instance being visited, made on first use:
/// a stamp per ray tells whether its entry belongs to the current visit, so nothing is cleared.
struct LocalRays {
    rays: Vec<Option<PreparedRay>>,
    stamps: Vec<u32>,
    visit: u32,
}

impl LocalRays {
    fn new(count: usize) -> Self {
        Self {
            rays: vec![None; count],
            stamps: vec![0; count],
            visit: 0,
        }
    }

    fn next_instance(&mut self) {
        self.visit += 1;
    }

    fn get(&mut self, k: usize, make: impl FnOnce() -> PreparedRay) -> &PreparedRay {
        if self.stamps[k] != self.visit {
            self.rays[k] = None;
            self.stamps[k] = self.visit;
        }
        self.rays[k].get_or_insert_with(make)
    }
}

/// A child box of a CwBvh node in `f64`, widened by one quantum on each side.
fn child_box(bvh: &CwBvh, node: usize, child: usize) -> (DVec3, DVec3) {
    let node = &bvh.nodes[node];
    let aabb = node.child_aabb(child);
    let quantum = node.compute_extent().as_dvec3();
    (aabb.min.as_dvec3() - quantum, aabb.max.as_dvec3() + quantum)
}

/// Visits the CwBvh under `bounds` for the rays of `tile`: `leaf(first_slot, count)` is called for
/// every leaf whose box may hold a hit nearer than the current hits of the rays it covers;
/// nearer children (by least mass) are visited first.
fn traverse(
    bvh: &CwBvh,
    bounds: &Bounds,
    packet: &RefCell<Packet>,
    mut leaf: impl FnMut(usize, usize),
) {
    let tile = packet.borrow().tile;
    if bvh.nodes.is_empty() {
        return;
    }
    let mut stack = vec![0usize];
    while let Some(index) = stack.pop() {
        let node = &bvh.nodes[index];
        let mut children = [(0.0, 0usize); 8];
        let mut count = 0;
        let current = packet.borrow();
        for child in (0..8).filter(|&c| !node.is_child_empty(c)) {
            let (lo, hi) = child_box(bvh, index, child);
            let max_t_in = |pixels| current.max_t_in(pixels);
            if let Some(min_mass) = bounds.box_may_hit(lo, hi, tile, current.nearest_t, max_t_in) {
                children[count] = (min_mass, child);
                count += 1;
            }
        }
        drop(current);
        let children = &mut children[..count];
        children.sort_by(|a, b| b.0.total_cmp(&a.0));
        // Farthest first onto the stack; leaves are handled nearest first right away.
        for &(_, child) in children.iter().filter(|(_, c)| !node.is_leaf(*c)) {
            stack.push(node.child_node_index(child) as usize);
        }
        for &(_, child) in children.iter().rev().filter(|(_, c)| node.is_leaf(*c)) {
            let (first, count) = node.child_primitives(child);
            leaf(first as usize, count as usize);
        }
    }
}

impl Accel {
    /// The closest hits of the camera's primary rays through the centres of `tile`'s pixels (row
    /// by row), tracing packets of up to `PACKET × PACKET` rays together. Equal to
    /// [`Accel::intersect`] on each ray.
    pub fn intersect_primary(&self, camera: &Camera, tile: Tile) -> Vec<Option<Hit>> {
        let mut hits = vec![None; tile.len()];
        let width = (tile.x1 - tile.x0) as usize;
        for py in (tile.y0..tile.y1).step_by(PACKET as usize) {
            for px in (tile.x0..tile.x1).step_by(PACKET as usize) {
                let block = Tile {
                    x0: px,
                    y0: py,
                    x1: (px + PACKET).min(tile.x1),
                    y1: (py + PACKET).min(tile.y1),
                };
                let packet = self.trace_packet(camera, block);
                for ((i, j), hit) in block.pixels().zip(packet.best) {
                    hits[(j - tile.y0) as usize * width + (i - tile.x0) as usize] = hit;
                }
            }
        }
        hits
    }

    fn trace_packet(&self, camera: &Camera, block: Tile) -> Packet {
        let directions: Vec<DVec3> = block
            .pixels()
            .map(|(i, j)| camera.pixel_ray_direction(i, j))
            .collect();
        let packet = RefCell::new(Packet {
            tile: block,
            origin: camera.position,
            best: vec![None; directions.len()],
            directions,
            nearest_t: f64::INFINITY,
        });
        let bounds = Bounds::new(camera, block);
        let mut local_rays = LocalRays::new(block.len());
        traverse(&self.tlas, &bounds, &packet, |first, count| {
            for slot in first..first + count {
                let instance = self.tlas.primitive_indices[slot];
                let entry = &self.instances[instance as usize];
                let local = bounds.to_local(&entry.transform);
                local_rays.next_instance();
                self.trace_instance(&packet, entry, instance, &local, &mut local_rays);
            }
        });
        packet.into_inner()
    }

    fn trace_instance(
        &self,
        packet: &RefCell<Packet>,
        entry: &InstanceEntry,
        instance: u32,
        bounds: &Bounds,
        local_rays: &mut LocalRays,
    ) {
        let blas = &self.blases[entry.blas];
        traverse(&blas.bvh, bounds, packet, |first, count| {
            let packet = &mut *packet.borrow_mut();
            let mut updated = false;
            for slot in first..first + count {
                updated |= test_triangle(blas, slot, instance, entry, bounds, packet, local_rays);
            }
            if updated {
                packet.update_nearest_t();
            }
        });
    }
}

/// Tests one BLAS triangle against the packet's rays whose pixel centres lie in its projected
/// bounding box (all rays when a vertex is not in front of the near plane). True if a hit improved.
fn test_triangle(
    blas: &Blas,
    slot: usize,
    instance: u32,
    entry: &InstanceEntry,
    bounds: &Bounds,
    packet: &mut Packet,
    local_rays: &mut LocalRays,
) -> bool {
    let triangle = &blas.triangles[slot];
    let vertices = triangle.map(|v| v.as_dvec3());
    let Some(pixels) = bounds.covered_pixels(&vertices, packet.tile) else {
        return false;
    };
    let mut updated = false;
    for (i, j) in pixels.pixels() {
        let k = packet.index(i, j);
        let ray = local_rays.get(k, || {
            entry.local_ray(&WorldRay {
                origin: packet.origin,
                direction: packet.directions[k],
            })
        });
        let best = &mut packet.best[k];
        let t_max = best.map_or(f32::INFINITY, |h| h.t);
        if let Some(hit) = blas.hit(ray, triangle, slot, instance, t_max) {
            if best.is_none_or(|b| hit.is_before(&b)) {
                *best = Some(hit);
                updated = true;
            }
        }
    }
    updated
}
