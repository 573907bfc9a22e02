//! Coherent primary rays: all rays of a small pixel block share the eye, so the block traverses the
//! BVH once. A node is skipped when its box lies outside the block's frustum, behind the near
//! plane, or beyond every ray's current hit (in mass, which is the ray parameter); at a leaf each
//! triangle is tested only against the rays whose pixel centres fall in its projected bounding box.
//! Every ray/triangle test is the single-ray watertight test, so the hits are the same.

use super::{triangle::PreparedRay, Accel, Blas, Hit, InstanceEntry, WorldRay, NEAR_MASS};
use crate::camera::Camera;
use crate::film::Tile;
use crate::transform::InstanceTransform;
use glam::{DVec3, Vec3A};
use obvhs::cwbvh::CwBvh;

/// Pixels on a side of a packet (a render tile is split into packets).
pub const PACKET: u32 = 8;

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

    /// The largest and smallest values over a box.
    fn range(&self, lo: DVec3, hi: DVec3) -> (f64, f64) {
        let pick = |take_hi: bool, l: f64, h: f64| if take_hi { h } else { l };
        let upper = DVec3::new(
            pick(self.n.x >= 0.0, lo.x, hi.x),
            pick(self.n.y >= 0.0, lo.y, hi.y),
            pick(self.n.z >= 0.0, lo.z, hi.z),
        );
        let lower = lo + hi - upper;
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

/// The packet's culling functions in one space: four frustum planes (inside ≥ 0), the mass, and
/// the two image coordinates before division by the mass (raster `x = a/m`, `y = b/m`, affine).
#[derive(Clone, Copy, Debug)]
struct Bounds {
    planes: [Affine; 4],
    mass: Affine,
    raster_x: Affine,
    raster_y: Affine,
}

impl Bounds {
    fn to_local(&self, t: &InstanceTransform) -> Self {
        Self {
            planes: self.planes.map(|p| p.to_local(t)),
            mass: self.mass.to_local(t),
            raster_x: self.raster_x.to_local(t),
            raster_y: self.raster_y.to_local(t),
        }
    }

    /// Whether a box may hold a hit for some ray of the packet nearer than `max_t`.
    fn may_hit(&self, lo: DVec3, hi: DVec3, max_t: f64) -> bool {
        let (min_mass, max_mass) = self.mass.range(lo, hi);
        max_mass >= f64::from(NEAR_MASS) * (1.0 - 1e-6)
            && min_mass <= max_t * (1.0 + 1e-6) + 1e-9
            && self.planes.iter().all(|p| p.range(lo, hi).1 >= 0.0)
    }
}

/// The rays of one packet: pixel block, world directions, current closest hits.
struct Packet {
    tile: Tile,
    origin: DVec3,
    directions: Vec<DVec3>,
    best: Vec<Option<Hit>>,
    /// The largest current hit distance over the packet (infinite while a ray has none).
    max_t: f64,
}

impl Packet {
    fn update_max_t(&mut self) {
        self.max_t = self.best.iter().fold(0.0, |m: f64, h| {
            m.max(h.map_or(f64::INFINITY, |h| f64::from(h.t)))
        });
    }
}

/// The culling functions of a packet in world space, from the camera and the packet's corners.
fn world_bounds(camera: &Camera, tile: Tile) -> Bounds {
    // Corner rays through the outermost pixel centres, pushed out by 1/64 pixel.
    let (x0, y0) = (
        f64::from(tile.x0) + 0.5 - 1.0 / 64.0,
        f64::from(tile.y0) + 0.5 - 1.0 / 64.0,
    );
    let (x1, y1) = (
        f64::from(tile.x1) - 0.5 + 1.0 / 64.0,
        f64::from(tile.y1) - 0.5 + 1.0 / 64.0,
    );
    let corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)].map(|(x, y)| camera.ray_direction(x, y));
    let centre = camera.ray_direction((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let eye = camera.position;
    let planes = std::array::from_fn(|k| {
        let mut n = corners[k].cross(corners[(k + 1) % 4]);
        if n.dot(centre) < 0.0 {
            n = -n;
        }
        let n = n.normalize();
        Affine { n, c: -n.dot(eye) }
    });
    // The mass and the raster coordinates times the mass are affine in the point: tabulate them
    // from the forward sandwich at E + 2N and its neighbours along the axes (all of mass ≥ sinθ).
    let at = |p: DVec3| {
        let mp = camera.project(p);
        let (rx, ry) = camera.raster_from_mass_point(mp).unwrap_or((0.0, 0.0));
        (mp.mass, rx * mp.mass, ry * mp.mass)
    };
    let base = eye + 2.0 * camera.view_normal();
    let (m0, a0, b0) = at(base);
    let mut coefficients = [DVec3::ZERO; 3];
    for (axis, unit) in [DVec3::X, DVec3::Y, DVec3::Z].into_iter().enumerate() {
        let (m, a, b) = at(base + unit);
        coefficients[0][axis] = m - m0;
        coefficients[1][axis] = a - a0;
        coefficients[2][axis] = b - b0;
    }
    let affine = |n: DVec3, value_at_base: f64| Affine {
        n,
        c: value_at_base - n.dot(base),
    };
    Bounds {
        planes,
        mass: affine(coefficients[0], m0),
        raster_x: affine(coefficients[1], a0),
        raster_y: affine(coefficients[2], b0),
    }
}

/// A child box of a CwBvh node in `f64`, widened by one quantum on each side.
fn child_box(bvh: &CwBvh, node: usize, child: usize) -> (DVec3, DVec3) {
    let node = &bvh.nodes[node];
    let aabb = node.child_aabb(child);
    let quantum = node.compute_extent().as_dvec3();
    (aabb.min.as_dvec3() - quantum, aabb.max.as_dvec3() + quantum)
}

/// Visits the CwBvh under `bounds`: `leaf(first_slot, count)` is called for every leaf whose box
/// may hold a hit nearer than `max_t()`; nearer children (by least mass) are visited first.
fn traverse(
    bvh: &CwBvh,
    bounds: &Bounds,
    mut max_t: impl FnMut() -> f64,
    mut leaf: impl FnMut(usize, usize),
) {
    if bvh.nodes.is_empty() {
        return;
    }
    let mut stack = vec![0usize];
    while let Some(index) = stack.pop() {
        let node = &bvh.nodes[index];
        let mut children: [(f64, usize); 8] = [(0.0, 0); 8];
        let mut count = 0;
        let limit = max_t();
        for child in 0..8 {
            if node.is_child_empty(child) {
                continue;
            }
            let (lo, hi) = child_box(bvh, index, child);
            if bounds.may_hit(lo, hi, limit) {
                children[count] = (bounds.mass.range(lo, hi).0, child);
                count += 1;
            }
        }
        let children = &mut children[..count];
        children.sort_by(|a, b| b.0.total_cmp(&a.0));
        // Farthest first onto the stack; leaves are handled nearest first right away.
        for &(_, child) in children.iter() {
            if !node.is_leaf(child) {
                stack.push(node.child_node_index(child) as usize);
            }
        }
        for &(_, child) in children.iter().rev() {
            if node.is_leaf(child) {
                let (first, count) = node.child_primitives(child);
                leaf(first as usize, count as usize);
            }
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
        let mut packet = Packet {
            tile: block,
            origin: camera.position,
            best: vec![None; directions.len()],
            directions,
            max_t: f64::INFINITY,
        };
        let bounds = world_bounds(camera, block);
        let packet_cell = std::cell::RefCell::new(&mut packet);
        traverse(
            &self.tlas,
            &bounds,
            || packet_cell.borrow().max_t,
            |first, count| {
                for slot in first..first + count {
                    let instance = self.tlas.primitive_indices[slot];
                    let entry = &self.instances[instance as usize];
                    let local = bounds.to_local(&entry.transform);
                    self.trace_instance(&mut packet_cell.borrow_mut(), entry, instance, &local);
                }
            },
        );
        packet
    }

    fn trace_instance(
        &self,
        packet: &mut Packet,
        entry: &InstanceEntry,
        instance: u32,
        bounds: &Bounds,
    ) {
        let blas = &self.blases[entry.blas];
        let mut local_rays: Vec<Option<PreparedRay>> = vec![None; packet.directions.len()];
        let packet = std::cell::RefCell::new(packet);
        traverse(
            &blas.bvh,
            bounds,
            || packet.borrow().max_t,
            |first, count| {
                let packet = &mut *packet.borrow_mut();
                let mut updated = false;
                for slot in first..first + count {
                    updated |=
                        test_triangle(blas, slot, instance, entry, bounds, packet, &mut local_rays);
                }
                if updated {
                    packet.update_max_t();
                }
            },
        );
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
    local_rays: &mut [Option<PreparedRay>],
) -> bool {
    let triangle = &blas.triangles[slot];
    let tile = packet.tile;
    let (mut i0, mut i1, mut j0, mut j1) = (tile.x0, tile.x1 - 1, tile.y0, tile.y1 - 1);
    let projected: Option<Vec<(f64, f64)>> = triangle
        .iter()
        .map(|v: &Vec3A| {
            let v = v.as_dvec3();
            let m = bounds.mass.at(v);
            (m > f64::from(NEAR_MASS))
                .then(|| (bounds.raster_x.at(v) / m, bounds.raster_y.at(v) / m))
        })
        .collect();
    if let Some(points) = projected {
        let pad = 1e-3;
        let (min_x, max_x) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                (l.min(p.0), h.max(p.0))
            });
        let (min_y, max_y) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                (l.min(p.1), h.max(p.1))
            });
        let first = |lo: f64| (lo - pad - 0.5).ceil();
        let last = |hi: f64| (hi + pad - 0.5).floor();
        let clamp = |v: f64, lo: u32, hi: u32| v.clamp(f64::from(lo), f64::from(hi)) as u32;
        if last(max_x) < f64::from(tile.x0)
            || first(min_x) > f64::from(tile.x1 - 1)
            || last(max_y) < f64::from(tile.y0)
            || first(min_y) > f64::from(tile.y1 - 1)
        {
            return false;
        }
        i0 = clamp(first(min_x), tile.x0, tile.x1 - 1);
        i1 = clamp(last(max_x), tile.x0, tile.x1 - 1);
        j0 = clamp(first(min_y), tile.y0, tile.y1 - 1);
        j1 = clamp(last(max_y), tile.y0, tile.y1 - 1);
    }
    let width = (tile.x1 - tile.x0) as usize;
    let mut updated = false;
    for j in j0..=j1 {
        for i in i0..=i1 {
            let k = (j - tile.y0) as usize * width + (i - tile.x0) as usize;
            let ray = local_rays[k].get_or_insert_with(|| {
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
    }
    updated
}
