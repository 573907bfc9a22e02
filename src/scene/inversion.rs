//! The inversion modifier: a mesh mapped through Goldman's inversion in a sphere,
//! `inv_Q(P) = Q − r²(P − Q)⁻¹ = Q + r²(P − Q)/‖P − Q‖²` (docs/math.md, "Inversion in the
//! sphere"), after an adaptive subdivision that keeps every mapped edge within a tolerance of the
//! circle arc it stands for.

use super::Mesh;
use crate::quat::Quaternion;
use glam::{DVec3, Vec2, Vec3};
use std::collections::HashMap;

/// Inversion in the sphere of centre `center` and radius `radius`, to within `tolerance`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inversion {
    /// The centre `Q`.
    pub center: DVec3,
    /// The radius `r`.
    pub radius: f64,
    /// How far an edge's image may stray from the mapped curve, in the mesh's units.
    pub tolerance: f64,
}

/// The most triangles one inverted mesh may have.
pub const MAX_INVERTED_TRIANGLES: usize = 1 << 24;

/// Why a mesh cannot be inverted.
#[derive(Debug, PartialEq)]
pub enum InversionError {
    /// Triangle `index` passes through the centre (its image would reach infinity).
    ThroughCenter {
        /// The triangle's index in its mesh.
        triangle: usize,
    },
    /// The tolerance asks for more triangles than allowed.
    TooFine,
}

impl Inversion {
    /// `inv_Q(P) = Q + r²(P − Q)/‖P − Q‖²`.
    pub fn map(&self, p: DVec3) -> DVec3 {
        let d = p - self.center;
        self.center + d * (self.radius * self.radius / d.length_squared())
    }

    /// The seed's form `Q − r²(P − Q)⁻¹`, with `P − Q` a pure quaternion whose inverse is
    /// `−(P − Q)/‖P − Q‖²`: the same map as [`Inversion::map`] (tested); `None` at `P = Q`.
    pub fn map_by_quaternion(&self, p: DVec3) -> Option<DVec3> {
        let inverse = Quaternion::pure(p - self.center).inverse()?;
        Some(self.center - inverse.vector * (self.radius * self.radius))
    }

    /// The unit normal of the surface's image at `p`'s image, from the normal `n` at `p`: the
    /// inversion's Jacobian is `r²/‖P − Q‖²` times the reflection `I − 2uuᵀ` (`u` the unit
    /// `P − Q`), so normals map by that reflection (and keep pointing into the image of the side
    /// they pointed into).
    pub fn map_normal(&self, p: DVec3, n: DVec3) -> DVec3 {
        let u = (p - self.center).normalize();
        n - 2.0 * n.dot(u) * u
    }

    /// How far the chord between the images of `a` and `b` strays from the image of the segment
    /// `ab`: a circle arc through `Q` when the line `ab` misses `Q` (its sagitta), a segment
    /// otherwise (0).
    pub fn edge_deviation(&self, a: DVec3, b: DVec3) -> f64 {
        let (q, r2) = (self.center, self.radius * self.radius);
        let along = b - a;
        let foot = a + along * ((q - a).dot(along) / along.length_squared());
        let h = (foot - q).length();
        let (ia, ib) = (self.map(a), self.map(b));
        if !(h > 0.0) || !along.length_squared().is_normal() {
            return 0.0;
        }
        // The image of the line is the circle through Q and inv(foot), its diameter r²/h.
        let center = (q + self.map(foot)) * 0.5;
        let radius = r2 / (2.0 * h);
        let mid = (ia + ib) * 0.5;
        let chord = ib - ia;
        let chord_dir = chord.normalize_or_zero();
        // The arc not through Q bulges away from Q: its midpoint is the circle's point on the
        // chord's perpendicular bisector, on the far side of the chord from Q.
        let away_from_q = {
            let toward_q = q - mid;
            -(toward_q - chord_dir * toward_q.dot(chord_dir))
        };
        let Some(side) = away_from_q.try_normalize() else {
            return 0.0;
        };
        // The bisector passes through the centre and meets the circle `radius` either side of it.
        ((center - mid).dot(side) + radius).max(0.0)
    }

    /// The mesh subdivided until every edge's image is within the tolerance of its arc, with every
    /// vertex mapped, windings flipped (inversion reverses orientation) and normals mapped, so that
    /// they keep pointing outward. UVs are interpolated and each piece keeps its triangle's
    /// colour and material. More than `max_triangles` (which should be at most
    /// [`MAX_INVERTED_TRIANGLES`]) are refused: at once when the mesh has more, or the estimate
    /// asks for more, and otherwise as soon as the subdivision makes more.
    pub fn apply(&self, mesh: &Mesh, max_triangles: usize) -> Result<Mesh, InversionError> {
        // Every triangle is at least one piece.
        if mesh.triangles.len() > max_triangles {
            return Err(InversionError::TooFine);
        }
        if let Some(triangle) = (0..mesh.triangles.len()).find(|&t| self.touches(mesh, t)) {
            return Err(InversionError::ThroughCenter { triangle });
        }
        if self.estimated_triangles(mesh) > max_triangles as f64 {
            return Err(InversionError::TooFine);
        }
        let pieces = Subdivision::new(self, mesh).run(max_triangles)?;
        Ok(self.mapped(mesh, &pieces))
    }

    /// About how many triangles the subdivision makes, so that a tolerance far too fine is refused
    /// at once rather than after building millions: halving an arc's chord divides its sagitta
    /// by about 4, so an edge deviating by `s` needs about `√(s/ε)` pieces, and a triangle the
    /// square of its worst edge's count.
    fn estimated_triangles(&self, mesh: &Mesh) -> f64 {
        (0..mesh.triangles.len())
            .map(|t| {
                let [a, b, c] = mesh.triangle_vertices(t).map(|v| v.as_dvec3());
                let worst = [(a, b), (b, c), (c, a)]
                    .map(|(p, q)| self.edge_deviation(p, q))
                    .into_iter()
                    .fold(0.0, f64::max);
                (worst / self.tolerance).sqrt().max(1.0).powi(2)
            })
            .sum()
    }

    /// Whether triangle `t` of `mesh` contains the centre (to within the `f32` grain of its
    /// coordinates, below which its image would be beyond any finite bound).
    fn touches(&self, mesh: &Mesh, t: usize) -> bool {
        let [a, b, c] = mesh.triangle_vertices(t).map(|v| v.as_dvec3());
        let grain = (a.abs().max(b.abs()).max(c.abs()).max_element() * f64::from(f32::EPSILON))
            .max(f64::MIN_POSITIVE);
        closest_on_triangle(self.center, [a, b, c]).distance(self.center) <= grain
    }

    /// The mapped mesh of `pieces`.
    fn mapped(&self, mesh: &Mesh, pieces: &Pieces) -> Mesh {
        let positions: Vec<Vec3> = (pieces.points.iter())
            .map(|&p| self.map(p).as_vec3())
            .collect();
        // Flipping the winding swaps corners 1 and 2, of the triangle and of its attributes.
        let flip = |[a, b, c]: [u32; 3]| [a, c, b];
        let triangles = pieces
            .triangles
            .iter()
            .map(|piece| flip(piece.corners))
            .collect();
        let surface = &mesh.surface;
        let mut out = Mesh {
            name: mesh.name.clone(),
            positions,
            parsed_positions: Vec::new(),
            triangles,
            color: mesh.color,
            triangle_colors: Vec::new(),
            surface: Default::default(),
        };
        for piece in &pieces.triangles {
            let parent = piece.parent as usize;
            if let Some(&color) = mesh.triangle_colors.get(parent) {
                out.triangle_colors.push(color);
            }
            if let Some(&material) = surface.triangle_materials.get(parent) {
                out.surface.triangle_materials.push(material);
            }
            let [w0, w1, w2] = piece.weights;
            if let Some(uvs) = surface.corner_uvs.get(parent) {
                let uv = |w: Vec2| uvs[0] * (1.0 - w.x - w.y) + uvs[1] * w.x + uvs[2] * w.y;
                out.surface.corner_uvs.push([uv(w0), uv(w2), uv(w1)]);
            }
            if let Some(normals) = surface.corner_normals.get(parent) {
                let normal = |w: Vec2, corner: u32| {
                    let n = normals[0] * (1.0 - w.x - w.y) + normals[1] * w.x + normals[2] * w.y;
                    let p = pieces.points[corner as usize];
                    self.map_normal(p, n.as_dvec3()).as_vec3()
                };
                let [c0, c1, c2] = piece.corners;
                out.surface
                    .corner_normals
                    .push([normal(w0, c0), normal(w2, c2), normal(w1, c1)]);
            }
        }
        out.surface.materials = surface.materials.clone();
        out
    }
}

/// The point of triangle `[a, b, c]` nearest `p` (Ericson, Real-Time Collision Detection, 5.1.5).
fn closest_on_triangle(p: DVec3, [a, b, c]: [DVec3; 3]) -> DVec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denominator = 1.0 / (va + vb + vc);
    a + ab * (vb * denominator) + ac * (vc * denominator)
}

/// A piece of an original triangle: its corners (indices into [`Pieces::points`]), the index of
/// the triangle it came from, and its corners' barycentric weights `(w1, w2)` in that triangle.
#[derive(Clone, Copy)]
struct Piece {
    corners: [u32; 3],
    parent: u32,
    weights: [Vec2; 3],
}

/// The subdivided mesh, before mapping.
struct Pieces {
    points: Vec<DVec3>,
    triangles: Vec<Piece>,
}

/// Splits edges at their midpoints while their images stray from their arcs by the tolerance or
/// more. Whether an edge is split depends on its two end points only, and a split edge's midpoint
/// is shared by both triangles beside it, so the subdivided mesh has no cracks.
struct Subdivision<'a> {
    inversion: &'a Inversion,
    pieces: Pieces,
    midpoints: HashMap<(u32, u32), Option<u32>>,
}

impl<'a> Subdivision<'a> {
    fn new(inversion: &'a Inversion, mesh: &Mesh) -> Self {
        let points = mesh.positions.iter().map(|p| p.as_dvec3()).collect();
        let corner_weights = [Vec2::ZERO, Vec2::X, Vec2::Y];
        let triangles = (mesh.triangles.iter().enumerate())
            .map(|(t, &corners)| Piece {
                corners,
                parent: t as u32,
                weights: corner_weights,
            })
            .collect();
        Self {
            inversion,
            pieces: Pieces { points, triangles },
            midpoints: HashMap::new(),
        }
    }

    /// The midpoint vertex of edge `(a, b)` if it is to be split.
    fn midpoint(&mut self, a: u32, b: u32) -> Option<u32> {
        let key = (a.min(b), a.max(b));
        if let Some(&known) = self.midpoints.get(&key) {
            return known;
        }
        let points = &mut self.pieces.points;
        let (pa, pb) = (points[key.0 as usize], points[key.1 as usize]);
        let split = self.inversion.edge_deviation(pa, pb) >= self.inversion.tolerance;
        let vertex = split.then(|| {
            points.push((pa + pb) * 0.5);
            (points.len() - 1) as u32
        });
        self.midpoints.insert(key, vertex);
        vertex
    }

    /// Splits until no edge needs it.
    fn run(mut self, max_triangles: usize) -> Result<Pieces, InversionError> {
        let mut pending = std::mem::take(&mut self.pieces.triangles);
        let mut done = Vec::new();
        while !pending.is_empty() {
            let mut next = Vec::new();
            for piece in pending {
                let [a, b, c] = piece.corners;
                let splits = [
                    self.midpoint(a, b),
                    self.midpoint(b, c),
                    self.midpoint(c, a),
                ];
                if splits.iter().all(Option::is_none) {
                    done.push(piece);
                } else {
                    next.extend(split(piece, splits));
                }
                if done.len() + next.len() > max_triangles {
                    return Err(InversionError::TooFine);
                }
            }
            pending = next;
        }
        self.pieces.triangles = done;
        Ok(self.pieces)
    }
}

/// The pieces of `piece` whose edges `ab`, `bc`, `ca` are split at the given midpoints (those that
/// are): 2, 3 or 4 triangles of the same winding.
fn split(piece: Piece, [mab, mbc, mca]: [Option<u32>; 3]) -> Vec<Piece> {
    let [a, b, c] = piece.corners;
    let [wa, wb, wc] = piece.weights;
    let half = |p: Vec2, q: Vec2| (p + q) * 0.5;
    let make = |corners: [u32; 3], weights: [Vec2; 3]| Piece {
        corners,
        parent: piece.parent,
        weights,
    };
    // Rotate so that the split edges come first in a fixed pattern.
    match (mab, mbc, mca) {
        (Some(ab), Some(bc), Some(ca)) => {
            let (wab, wbc, wca) = (half(wa, wb), half(wb, wc), half(wc, wa));
            vec![
                make([a, ab, ca], [wa, wab, wca]),
                make([ab, b, bc], [wab, wb, wbc]),
                make([ca, bc, c], [wca, wbc, wc]),
                make([ab, bc, ca], [wab, wbc, wca]),
            ]
        }
        (Some(_), None, None) | (Some(_), Some(_), None) => split_from(piece, [mab, mbc, mca]),
        _ => {
            // Rotate the corners (b, c, a) until the first edge is split.
            let rotated = make([b, c, a], [wb, wc, wa]);
            split(rotated, [mbc, mca, mab])
        }
    }
}

/// [`split`] for the patterns where `ab` is split, and `bc` may be: 2 or 3 triangles.
fn split_from(piece: Piece, [mab, mbc, _]: [Option<u32>; 3]) -> Vec<Piece> {
    let [a, b, c] = piece.corners;
    let [wa, wb, wc] = piece.weights;
    let make = |corners: [u32; 3], weights: [Vec2; 3]| Piece {
        corners,
        parent: piece.parent,
        weights,
    };
    let ab = mab.expect("ab is split");
    let wab = (wa + wb) * 0.5;
    match mbc {
        None => vec![
            make([a, ab, c], [wa, wab, wc]),
            make([ab, b, c], [wab, wb, wc]),
        ],
        Some(bc) => {
            let wbc = (wb + wc) * 0.5;
            vec![
                make([a, ab, c], [wa, wab, wc]),
                make([ab, b, bc], [wab, wb, wbc]),
                make([ab, bc, c], [wab, wbc, wc]),
            ]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn inversion(center: [f64; 3], radius: f64) -> Inversion {
        Inversion {
            center: DVec3::from(center),
            radius,
            tolerance: 1e-3,
        }
    }

    fn point() -> impl Strategy<Value = [f64; 3]> {
        [-50.0..50.0f64, -50.0..50.0f64, -50.0..50.0f64]
    }

    proptest! {
        #[test]
        fn inversion_is_an_involution(q in point(), p in point(), r in 0.01..20.0f64) {
            let inv = inversion(q, r);
            let p = DVec3::from(p);
            prop_assume!(p.distance(inv.center) > 1e-3);
            let back = inv.map(inv.map(p));
            // Rounding grows by the second map's stretch at the first's image: ‖P − Q‖²/r².
            let d2 = p.distance_squared(inv.center);
            let stretch = 1.0 + d2 / (r * r) + r * r / d2;
            prop_assert!(back.distance(p) <= 1e-13 * (1.0 + p.length() + inv.center.length())
                * stretch, "{p} -> {back}");
        }

        #[test]
        fn the_quaternion_form_is_the_vector_form(q in point(), p in point(), r in 0.01..20.0f64) {
            let inv = inversion(q, r);
            let p = DVec3::from(p);
            prop_assume!(p.distance(inv.center) > 1e-3);
            let (a, b) = (inv.map(p), inv.map_by_quaternion(p).unwrap());
            prop_assert!(a.distance(b) <= 1e-12 * (1.0 + a.length()), "{a} vs {b}");
        }

        /// The deviation of an edge is the largest distance from its chord to the images of the
        /// segment's points (sampled densely).
        #[test]
        fn edge_deviation_is_the_arcs_sagitta(q in point(), a in point(), b in point(), r in 0.5..20.0f64) {
            let inv = inversion(q, r);
            let (a, b) = (DVec3::from(a), DVec3::from(b));
            let near = closest_on_triangle(inv.center, [a, b, b]).distance(inv.center);
            prop_assume!(near > 0.5 && a.distance(b) > 1e-3);
            let (ia, ib) = (inv.map(a), inv.map(b));
            let chord = ib - ia;
            let sampled = (0..=2000).map(|k| {
                let p = inv.map(a.lerp(b, f64::from(k) / 2000.0));
                let along = (p - ia).dot(chord) / chord.length_squared();
                (p - (ia + chord * along.clamp(0.0, 1.0))).length()
            }).fold(0.0, f64::max);
            let exact = inv.edge_deviation(a, b);
            prop_assert!(sampled <= exact * (1.0 + 1e-6) + 1e-9, "{sampled} > {exact}");
            prop_assert!(sampled >= exact * 0.98 - 1e-9, "{sampled} < {exact}");
        }
    }

    /// A square of side 2 around the foot of the centre, `h` from it, split in two triangles.
    fn square(h: f32) -> Mesh {
        Mesh {
            name: "square".into(),
            positions: vec![
                Vec3::new(-1.0, -1.0, h),
                Vec3::new(1.0, -1.0, h),
                Vec3::new(1.0, 1.0, h),
                Vec3::new(-1.0, 1.0, h),
            ],
            parsed_positions: Vec::new(),
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            color: Vec3::ONE,
            triangle_colors: Vec::new(),
            surface: Default::default(),
        }
    }

    #[test]
    fn a_plane_becomes_a_sphere_through_the_centre() {
        let (h, r) = (2.0, 3.0);
        let inv = Inversion {
            center: DVec3::ZERO,
            radius: r,
            tolerance: 1e-4,
        };
        let mesh = inv
            .apply(&square(h as f32), MAX_INVERTED_TRIANGLES)
            .unwrap();
        let sphere_center = DVec3::new(0.0, 0.0, r * r / (2.0 * h));
        for p in &mesh.positions {
            let off = (p.as_dvec3().distance(sphere_center) - r * r / (2.0 * h)).abs();
            assert!(off < 1e-5, "{p} is {off} off the sphere");
        }
        // The square faced away from Q, into the half-space that becomes the ball: its image
        // faces into the ball. The subdivision leaves no cracks: inner edges have two triangles.
        let mut edges = HashMap::new();
        for (t, tri) in mesh.triangles.iter().enumerate() {
            let normal = mesh.triangle_normal(t);
            let centroid = tri
                .iter()
                .map(|&v| mesh.positions[v as usize].as_dvec3())
                .sum::<DVec3>()
                / 3.0;
            assert!(
                normal.dot(centroid - sphere_center) < 0.0,
                "triangle {t} faces out of the ball"
            );
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        let border = edges.values().filter(|&&n| n == 1).count();
        assert!(edges.values().all(|&n| n <= 2));
        assert!(
            border > 0 && border < edges.len() / 4,
            "{border} of {} edges on the border",
            edges.len()
        );
    }

    /// Six times the signed volume a closed mesh encloses: positive when its normals point out.
    fn signed_volume(mesh: &Mesh) -> f64 {
        (0..mesh.triangles.len())
            .map(|t| {
                let [a, b, c] = mesh.triangle_vertices(t).map(|v| v.as_dvec3());
                a.dot(b.cross(c))
            })
            .sum()
    }

    #[test]
    fn a_closed_mesh_keeps_its_normals_outward() {
        let (positions, triangles) = crate::scene::builtin::cube();
        let cube = Mesh {
            positions,
            triangles,
            ..square(0.0)
        };
        assert!(signed_volume(&cube) > 0.0);
        for center in [[0.0, 0.0, 3.0], [2.5, -1.0, 0.5], [0.0, 0.0, -40.0]] {
            let inv = Inversion {
                center: DVec3::from(center),
                radius: 2.0,
                tolerance: 1e-3,
            };
            let inverted = inv.apply(&cube, MAX_INVERTED_TRIANGLES).unwrap();
            assert!(signed_volume(&inverted) > 0.0, "about {center:?}");
            // Vertex normals agree with the faces' orientation.
            if let Some(normals) = inverted.surface.corner_normals.first() {
                assert!(normals[0].as_dvec3().dot(inverted.triangle_normal(0)) > 0.0);
            }
        }
    }

    #[test]
    fn a_mesh_through_the_centre_is_refused() {
        let inv = Inversion {
            center: DVec3::new(0.5, 0.2, 2.0),
            radius: 1.0,
            tolerance: 1e-3,
        };
        assert!(matches!(
            inv.apply(&square(2.0), MAX_INVERTED_TRIANGLES),
            Err(InversionError::ThroughCenter { .. })
        ));
        let too_fine = Inversion {
            center: DVec3::new(0.0, 0.0, 1.999),
            radius: 1.0,
            tolerance: 1e-9,
        };
        let made = too_fine.apply(&square(2.0), 10_000);
        assert_eq!(made.err(), Some(InversionError::TooFine));
        // More triangles than allowed to begin with are refused before anything is made.
        assert_eq!(
            inv.apply(&square(5.0), 1).err(),
            Some(InversionError::TooFine)
        );
    }
}
