//! The software rasterizer: the forward perspective sandwich moves every vertex to a mass-point
//! (mass = clip-space w, Theorem 5), triangles are clipped against a near plane *in mass* before any
//! division, covered pixel centres follow a top-left fill rule, and the smaller positive mass wins.
//! Depth is interpolated perspective-correctly (1/m is affine on the image plane) and written as
//! `d = m/sinθ`, the same quantity the ray tracer writes as `t/sinθ` (docs/math.md).

use crate::camera::Camera;
use crate::film::{ChannelSet, Film, Sample, Tile, TileWriter, TILE};
use crate::quat::MassPoint;
use crate::render::Shader;
use crate::scene::Scene;
use indicatif::ProgressBar;
use rayon::prelude::*;
use std::cmp::Ordering;
use std::sync::atomic::AtomicBool;

/// A vertex on the image: raster position (pixels, y down) and `1/m`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct ScreenVertex {
    x: f64,
    y: f64,
    inv_mass: f64,
}

impl ScreenVertex {
    /// A total order on positions, so that an edge shared by two triangles is always evaluated
    /// from the same endpoint and both see bit-identical edge values.
    fn position_order(&self, other: &Self) -> Ordering {
        self.x.total_cmp(&other.x).then(self.y.total_cmp(&other.y))
    }
}

/// A triangle ready to scan: positive orientation, its pixel bounds, and what it belongs to.
#[derive(Clone, Copy, Debug)]
struct ScreenTriangle {
    vertices: [ScreenVertex; 3],
    instance: u32,
    primitive: u32,
    /// Inclusive pixel bounds `(i0, j0, i1, j1)` of the pixel centres it may cover.
    bounds: (u32, u32, u32, u32),
}

/// `(b − a) × (p − a)` on the raster plane: positive when `p` is to the right of `a → b` with y down.
#[inline(always)]
fn orient(a: &ScreenVertex, b: &ScreenVertex, px: f64, py: f64) -> f64 {
    (b.x - a.x) * (py - a.y) - (b.y - a.y) * (px - a.x)
}

/// The edge `a → b` as its edge function will be evaluated: from the lesser endpoint of the pair,
/// with the sign that restores the direction, so that the neighbour across the edge computes
/// exactly the negated value.
#[derive(Clone, Copy, Debug)]
struct Edge {
    from: ScreenVertex,
    to: ScreenVertex,
    sign: f64,
}

impl Edge {
    #[inline(always)]
    fn new(a: &ScreenVertex, b: &ScreenVertex) -> Self {
        if a.position_order(b) == Ordering::Greater {
            Self {
                from: *b,
                to: *a,
                sign: -1.0,
            }
        } else {
            Self {
                from: *a,
                to: *b,
                sign: 1.0,
            }
        }
    }

    /// The edge function of `a → b` at a point.
    #[inline(always)]
    fn at(&self, px: f64, py: f64) -> f64 {
        self.sign * orient(&self.from, &self.to, px, py)
    }
}

/// The edge function of `a → b` at a point (see [`Edge`]).
#[cfg(test)]
fn edge(a: &ScreenVertex, b: &ScreenVertex, px: f64, py: f64) -> f64 {
    Edge::new(a, b).at(px, py)
}

/// Top-left rule for a positively oriented triangle in y-down raster space: a pixel centre exactly
/// on an edge belongs to the triangle only if the edge is a top edge (horizontal, going right) or a
/// left edge (going up). The neighbour sees the reversed edge, which is neither: drawn once.
#[inline(always)]
fn owns_edge(a: &ScreenVertex, b: &ScreenVertex) -> bool {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    dy < 0.0 || (dy == 0.0 && dx > 0.0)
}

/// A total order on mass-points, to compute a clip intersection from the same endpoint whichever
/// triangle asks (neighbours then share the new vertex bit for bit).
fn mass_point_order(a: &MassPoint, b: &MassPoint) -> Ordering {
    a.mass
        .total_cmp(&b.mass)
        .then(a.vector.x.total_cmp(&b.vector.x))
        .then(a.vector.y.total_cmp(&b.vector.y))
        .then(a.vector.z.total_cmp(&b.vector.z))
}

/// The point of segment `p q` with mass exactly `near` (the sandwich is linear, so mass-points
/// interpolate linearly before any division).
fn near_crossing(p: &MassPoint, q: &MassPoint, near: f64) -> MassPoint {
    let (p, q) = if mass_point_order(p, q) == Ordering::Greater {
        (q, p)
    } else {
        (p, q)
    };
    let s = (near - p.mass) / (q.mass - p.mass);
    MassPoint::new(near, p.vector + (q.vector - p.vector) * s)
}

/// Sutherland–Hodgman against the near plane `m = near` in mass (the camera's
/// [`Camera::near_mass`], as the ray tracer's): the part of the triangle with `m ≥ near`, as a
/// polygon of up to four mass-points (none when it lies wholly in front of the near plane).
fn clip_to_near(triangle: [MassPoint; 3], near: f64) -> Vec<MassPoint> {
    let mut polygon = Vec::with_capacity(4);
    for k in 0..3 {
        let (p, q) = (&triangle[k], &triangle[(k + 1) % 3]);
        let (p_in, q_in) = (p.mass >= near, q.mass >= near);
        if p_in {
            polygon.push(*p);
        }
        if p_in != q_in {
            polygon.push(near_crossing(p, q, near));
        }
    }
    polygon
}

/// The raster position and `1/m` of a mass-point in front of the near plane.
#[inline(always)]
fn screen_vertex(camera: &Camera, mp: &MassPoint) -> Option<ScreenVertex> {
    if mp.mass < f64::from(camera.near_mass()) {
        return None;
    }
    let (x, y) = camera.raster_from_mass_point(*mp)?;
    Some(ScreenVertex {
        x,
        y,
        inv_mass: 1.0 / mp.mass,
    })
}

/// A screen triangle, positively oriented, unless it is edge-on or off the image.
#[inline(always)]
fn push_triangle(
    camera: &Camera,
    [a, mut b, mut c]: [ScreenVertex; 3],
    instance: u32,
    primitive: u32,
    out: &mut Vec<ScreenTriangle>,
) {
    let area = orient(&a, &b, c.x, c.y);
    if area == 0.0 || !area.is_finite() {
        return;
    }
    if area < 0.0 {
        std::mem::swap(&mut b, &mut c);
    }
    if let Some(bounds) = pixel_bounds(&[a, b, c], camera.width, camera.height) {
        out.push(ScreenTriangle {
            vertices: [a, b, c],
            instance,
            primitive,
            bounds,
        });
    }
}

/// Projects a clipped polygon and splits it into a fan of screen triangles.
fn screen_triangles(
    camera: &Camera,
    polygon: &[MassPoint],
    instance: u32,
    primitive: u32,
    out: &mut Vec<ScreenTriangle>,
) {
    let project = |mp: &MassPoint| screen_vertex(camera, mp);
    let Some(vertices) = polygon.iter().map(project).collect::<Option<Vec<_>>>() else {
        return;
    };
    for k in 1..vertices.len().saturating_sub(1) {
        push_triangle(
            camera,
            [vertices[0], vertices[k], vertices[k + 1]],
            instance,
            primitive,
            out,
        );
    }
}

/// The inclusive range of pixels whose centres `(i + ½, j + ½)` lie in the triangle's bounding box,
/// clipped to the image; `None` when it is off-image.
#[inline(always)]
fn pixel_bounds(v: &[ScreenVertex; 3], width: u32, height: u32) -> Option<(u32, u32, u32, u32)> {
    let (min_x, max_x) = (
        v[0].x.min(v[1].x).min(v[2].x),
        v[0].x.max(v[1].x).max(v[2].x),
    );
    let (min_y, max_y) = (
        v[0].y.min(v[1].y).min(v[2].y),
        v[0].y.max(v[1].y).max(v[2].y),
    );
    let first = |lo: f64| (lo - 0.5).ceil().max(0.0);
    let last = |hi: f64, size: u32| (hi - 0.5).floor().min(f64::from(size) - 1.0);
    let (i0, i1) = (first(min_x), last(max_x, width));
    let (j0, j1) = (first(min_y), last(max_y, height));
    (i0 <= i1 && j0 <= j1).then_some((i0 as u32, j0 as u32, i1 as u32, j1 as u32))
}

/// The pixels of row `py` that may be inside the triangle, within `[first, last]`: each edge
/// function is linear along the row, `e(x) = A·x + B`, and bounds x on one side. The span is widened
/// by a pixel, so it only prunes: coverage is still decided by the exact edge tests.
#[inline(always)]
fn row_span(v: &[ScreenVertex; 3], py: f64, first: u32, last: u32) -> Option<(u32, u32)> {
    let (mut lo, mut hi) = (f64::from(first) + 0.5, f64::from(last) + 0.5);
    for k in 0..3 {
        let (a, b) = (&v[(k + 1) % 3], &v[(k + 2) % 3]);
        let slope = -(b.y - a.y);
        if slope == 0.0 {
            continue;
        }
        let crossing = a.x + (b.x - a.x) * (py - a.y) / (b.y - a.y);
        if !crossing.is_finite() {
            continue;
        }
        if slope > 0.0 {
            lo = lo.max(crossing - 1.0);
        } else {
            hi = hi.min(crossing + 1.0);
        }
    }
    let (first_px, last_px) = ((lo - 0.5).ceil(), (hi - 0.5).floor());
    (first_px <= last_px).then_some((first_px as u32, last_px as u32))
}

/// Rows of a triangle spanning fewer pixel columns than this are not narrowed by [`row_span`].
const NARROW: u32 = 4;

/// Triangles per parallel chunk of the set-up.
const SETUP_CHUNK: usize = 4096;

/// Every instance's triangles, clipped and projected, in (instance, triangle) order, in pieces of
/// up to `SETUP_CHUNK` mesh triangles (never gathered into one frame-sized array). Vertices are
/// projected once each; a triangle wholly in front of the near plane takes them as they are, one
/// that crosses it is clipped in mass first.
fn setup(scene: &Scene) -> Vec<Vec<ScreenTriangle>> {
    let camera = &scene.camera;
    let near = f64::from(camera.near_mass());
    let mut pieces = Vec::new();
    for (index, instance) in scene.instances.iter().enumerate() {
        let mesh = &scene.meshes[instance.mesh];
        let project = |p: &glam::Vec3| {
            camera.project(instance.transform.world_from_local_point(p.as_dvec3()))
        };
        let projected: Vec<MassPoint> = mesh.positions.par_iter().map(project).collect();
        let screen: Vec<Option<ScreenVertex>> = projected
            .par_iter()
            .map(|mp| crate::cpu::dispatch(|| screen_vertex(camera, mp)))
            .collect();
        let instance_pieces: Vec<Vec<ScreenTriangle>> = mesh
            .triangles
            .par_chunks(SETUP_CHUNK)
            .enumerate()
            .map(|(chunk, triangles)| {
                crate::cpu::dispatch(
                    #[inline(always)]
                    || {
                        let mut local = Vec::with_capacity(triangles.len());
                        for (k, triangle) in triangles.iter().enumerate() {
                            let primitive = (chunk * SETUP_CHUNK + k) as u32;
                            let corners = triangle.map(|v| v as usize);
                            if let [Some(a), Some(b), Some(c)] = corners.map(|v| screen[v]) {
                                push_triangle(
                                    camera,
                                    [a, b, c],
                                    index as u32,
                                    primitive,
                                    &mut local,
                                );
                            } else if corners.iter().any(|&v| projected[v].mass >= near) {
                                let polygon = clip_to_near(corners.map(|v| projected[v]), near);
                                screen_triangles(
                                    camera,
                                    &polygon,
                                    index as u32,
                                    primitive,
                                    &mut local,
                                );
                            }
                        }
                        local
                    },
                )
            })
            .collect();
        pieces.extend(instance_pieces);
    }
    pieces
}

/// A screen triangle by its piece of the set-up and its place there.
#[derive(Clone, Copy, Debug)]
struct TriangleRef {
    piece: u32,
    index: u32,
}

/// The nearest surface found so far at a pixel: mass, then (instance, primitive) to break ties
/// the way the ray tracer does.
#[derive(Clone, Copy, Debug)]
struct Fragment {
    mass: f64,
    instance: u32,
    primitive: u32,
}

impl Fragment {
    #[inline(always)]
    fn is_before(&self, other: &Fragment) -> bool {
        (self.mass, self.instance, self.primitive) < (other.mass, other.instance, other.primitive)
    }
}

/// Rasterizes the scene's camera view into a film of `channels` (only what they need is shaded).
/// The result is independent of triangle and thread order: coverage follows the fill rule and each
/// pixel keeps the least `(mass, instance, primitive)`.
pub fn rasterize(scene: &Scene, progress: &ProgressBar, channels: ChannelSet) -> Film {
    let image = Tile::full(scene.camera.width, scene.camera.height);
    rasterize_window(scene, progress, channels, image)
}

/// [`rasterize`] of only the pixels of `window` (`--crop`, `--tile`): each is the same, bit for
/// bit, as in the whole image.
pub fn rasterize_window(
    scene: &Scene,
    progress: &ProgressBar,
    channels: ChannelSet,
    window: Tile,
) -> Film {
    let never = AtomicBool::new(false);
    rasterize_window_until(scene, progress, channels, window, &never)
        .expect("a rasterization that is never stopped finishes")
}

/// [`rasterize_window`], stopping once `stop` is set ([`Film::from_tiles_until`]): `None` then.
pub fn rasterize_window_until(
    scene: &Scene,
    progress: &ProgressBar,
    channels: ChannelSet,
    window: Tile,
    stop: &AtomicBool,
) -> Option<Film> {
    let camera = &scene.camera;
    let pieces = setup(scene);
    let bins = bin(&pieces, camera.width, camera.height);
    let tiles_across = camera.width.div_ceil(TILE) as usize;
    let shader = Shader::new(scene, channels);
    Film::from_tiles_until(window, channels, progress, stop, |tile, writer| {
        let bin = &bins[(tile.y0 / TILE) as usize * tiles_across + (tile.x0 / TILE) as usize];
        crate::cpu::dispatch(|| rasterize_tile(&shader, camera, &pieces, bin, tile, writer));
    })
}

/// The triangles overlapping each tile, row-major over tiles.
fn bin(pieces: &[Vec<ScreenTriangle>], width: u32, height: u32) -> Vec<Vec<TriangleRef>> {
    let tiles_across = width.div_ceil(TILE) as usize;
    let mut bins = vec![Vec::new(); tiles_across * height.div_ceil(TILE) as usize];
    for (piece, triangles) in pieces.iter().enumerate() {
        for (index, t) in triangles.iter().enumerate() {
            let (i0, j0, i1, j1) = t.bounds;
            let reference = TriangleRef {
                piece: piece as u32,
                index: index as u32,
            };
            for ty in j0 / TILE..=j1 / TILE {
                for tx in i0 / TILE..=i1 / TILE {
                    bins[ty as usize * tiles_across + tx as usize].push(reference);
                }
            }
        }
    }
    bins
}

#[inline(always)]
fn rasterize_tile(
    shader: &Shader,
    camera: &Camera,
    pieces: &[Vec<ScreenTriangle>],
    bin: &[TriangleRef],
    tile: Tile,
    writer: &mut TileWriter,
) {
    let tile_width = (tile.x1 - tile.x0) as usize;
    let mut nearest: Vec<Option<Fragment>> = vec![None; tile.pixel_count()];
    for reference in bin {
        let t = &pieces[reference.piece as usize][reference.index as usize];
        let (i0, j0, i1, j1) = t.bounds;
        let [a, b, c] = &t.vertices;
        let owns = [owns_edge(b, c), owns_edge(c, a), owns_edge(a, b)];
        let edges = [Edge::new(b, c), Edge::new(c, a), Edge::new(a, b)];
        for j in j0.max(tile.y0)..=j1.min(tile.y1 - 1) {
            let py = f64::from(j) + 0.5;
            let (first, last) = (i0.max(tile.x0), i1.min(tile.x1 - 1));
            // Narrow triangles (most of a dense mesh) test their few pixels directly.
            let span = if last - first < NARROW {
                Some((first, last))
            } else {
                row_span(&t.vertices, py, first, last)
            };
            let Some((first, last)) = span else {
                continue;
            };
            for i in first..=last {
                let px = f64::from(i) + 0.5;
                // Edge functions opposite a, b, c: the unnormalised barycentrics of the centre.
                let weights = edges.map(|e| e.at(px, py));
                let inside = weights
                    .iter()
                    .zip(owns)
                    .all(|(&w, owned)| w > 0.0 || (w == 0.0 && owned));
                if !inside {
                    continue;
                }
                let total = weights[0] + weights[1] + weights[2];
                let inv_mass =
                    (weights[0] * a.inv_mass + weights[1] * b.inv_mass + weights[2] * c.inv_mass)
                        / total;
                let fragment = Fragment {
                    mass: 1.0 / inv_mass,
                    instance: t.instance,
                    primitive: t.primitive,
                };
                let slot =
                    &mut nearest[(j - tile.y0) as usize * tile_width + (i - tile.x0) as usize];
                if slot.is_none_or(|n| fragment.is_before(&n)) {
                    *slot = Some(fragment);
                }
            }
        }
    }
    for ((i, j), fragment) in tile.pixels().zip(nearest) {
        let sample = fragment.map_or(Sample::MISS, |f| {
            let direction = camera.pixel_ray_direction(i, j);
            shader.shade(
                f.instance,
                f.primitive,
                || {
                    shader
                        .mesh_of(f.instance)
                        .triangle_normal(f.primitive as usize)
                },
                // The pixel-centre ray's point at the fragment's mass (its ray parameter).
                || {
                    shader.barycentrics_at(
                        f.instance,
                        f.primitive,
                        camera.position + f.mass * direction,
                    )
                },
                direction,
                f.mass,
            )
        });
        writer.set(i, j, &sample);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn sv(x: f64, y: f64) -> ScreenVertex {
        ScreenVertex {
            x,
            y,
            inv_mass: 1.0,
        }
    }

    /// Two triangles sharing a diagonal cover every pixel centre of a square exactly once, even
    /// where centres lie exactly on the shared edge and on the outer edges.
    #[test]
    fn shared_edges_are_drawn_exactly_once() {
        // A 4×4-pixel square with corners on pixel centres, split along the diagonal through
        // centres: many centres lie exactly on edges.
        let (p, q, r, s) = (sv(0.5, 0.5), sv(4.5, 0.5), sv(4.5, 4.5), sv(0.5, 4.5));
        for (first, second) in [([p, q, r], [p, r, s]), ([q, r, s], [q, s, p])] {
            let mut counts = [[0; 6]; 6];
            for tri in [first, second] {
                let [a, mut b, mut c] = tri;
                if orient(&a, &b, c.x, c.y) < 0.0 {
                    std::mem::swap(&mut b, &mut c);
                }
                let owns = [owns_edge(&b, &c), owns_edge(&c, &a), owns_edge(&a, &b)];
                for (j, row) in counts.iter_mut().enumerate() {
                    for (i, count) in row.iter_mut().enumerate() {
                        let (px, py) = (i as f64 + 0.5, j as f64 + 0.5);
                        let w = [
                            edge(&b, &c, px, py),
                            edge(&c, &a, px, py),
                            edge(&a, &b, px, py),
                        ];
                        if w.iter().zip(owns).all(|(&w, o)| w > 0.0 || (w == 0.0 && o)) {
                            *count += 1;
                        }
                    }
                }
            }
            // Centres 0..=4 in x and y lie in the closed square; the top-left rule keeps the left and
            // top sides and drops the right and bottom ones: exactly the 4×4 pixels 0..4.
            for (j, row) in counts.iter().enumerate() {
                for (i, &count) in row.iter().enumerate() {
                    let expected = usize::from(i < 4 && j < 4);
                    assert_eq!(count, expected, "pixel ({i}, {j})");
                }
            }
        }
    }

    #[test]
    fn edge_values_of_neighbours_are_exact_negations() {
        let (a, b) = (sv(0.1, 0.7), sv(3.3, 9.1));
        for (px, py) in [(1.5, 2.5), (2.0, 5.9), (7.5, 0.5)] {
            assert_eq!(edge(&a, &b, px, py), -edge(&b, &a, px, py));
        }
    }

    #[test]
    fn near_clipping_keeps_the_part_in_front_and_shares_crossings() {
        let front = MassPoint::new(2.0, DVec3::new(0.0, 0.0, 1.0));
        let behind = MassPoint::new(-1.0, DVec3::new(1.0, 0.0, 0.0));
        let side = MassPoint::new(1.0, DVec3::new(0.0, 1.0, 0.0));
        let near = 1e-4;
        let polygon = clip_to_near([front, behind, side], near);
        assert_eq!(polygon.len(), 4);
        assert!(polygon.iter().all(|p| p.mass >= near));
        assert_eq!(
            near_crossing(&front, &behind, near),
            near_crossing(&behind, &front, near)
        );
        assert!(clip_to_near([behind, behind, behind], near).is_empty());
        assert_eq!(clip_to_near([front, side, front], near).len(), 3);
    }
}
