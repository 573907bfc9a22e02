//! Built-in procedural meshes (`builtin = "cube" | "plane" | "sphere" | "torus"`), so that scenes
//! and benchmarks need no large files.

use glam::Vec3;
use std::f32::consts::{PI, TAU};

/// Largest `segments` accepted (a sphere of 4096 segments has 2·4096·2047 ≈ 16.8M triangles).
pub const MAX_SEGMENTS: u32 = 4096;

/// Vertex positions and counter-clockwise (outward-facing) triangles.
pub type Geometry = (Vec<Vec3>, Vec<[u32; 3]>);

/// The cube `[-1, 1]³`: 8 vertices, 12 triangles.
pub fn cube() -> Geometry {
    let positions = (0..8)
        .map(|i| {
            let pick = |bit: u32| if i & bit != 0 { 1.0 } else { -1.0 };
            Vec3::new(pick(1), pick(2), pick(4))
        })
        .collect();
    // Faces as quads (a, b, c, d) counter-clockwise seen from outside.
    let quads = [
        [0, 4, 6, 2], // -X
        [1, 3, 7, 5], // +X
        [0, 1, 5, 4], // -Y
        [2, 6, 7, 3], // +Y
        [0, 2, 3, 1], // -Z
        [4, 5, 7, 6], // +Z
    ];
    let triangles = quads
        .iter()
        .flat_map(|&[a, b, c, d]| [[a, b, c], [a, c, d]])
        .collect();
    (positions, triangles)
}

/// The square `[-1, 1]²` in the XZ plane, facing +Y: 4 vertices, 2 triangles.
pub fn plane() -> Geometry {
    let positions = vec![
        Vec3::new(-1.0, 0.0, -1.0),
        Vec3::new(-1.0, 0.0, 1.0),
        Vec3::new(1.0, 0.0, 1.0),
        Vec3::new(1.0, 0.0, -1.0),
    ];
    (positions, vec![[0, 1, 2], [0, 2, 3]])
}

/// A closed UV sphere of unit radius with `segments` around and `segments / 2` rings:
/// `2·segments·(rings − 1)` triangles. With `bumpy`, the radius is `1 + 0.06·sin 5ϑ·cos 7φ`
/// (the benchmark sphere of issue 4).
pub fn sphere(segments: u32, bumpy: bool) -> Geometry {
    let rings = (segments / 2).max(2);
    let radius = |polar: f32, azimuth: f32| {
        if bumpy {
            1.0 + 0.06 * (5.0 * polar).sin() * (7.0 * azimuth).cos()
        } else {
            1.0
        }
    };
    let mut positions = vec![Vec3::Y * radius(0.0, 0.0)];
    for ring in 1..rings {
        let polar = PI * ring as f32 / rings as f32;
        for s in 0..segments {
            let azimuth = TAU * s as f32 / segments as f32;
            let dir = Vec3::new(
                polar.sin() * azimuth.cos(),
                polar.cos(),
                -polar.sin() * azimuth.sin(),
            );
            positions.push(dir * radius(polar, azimuth));
        }
    }
    positions.push(Vec3::NEG_Y * radius(PI, 0.0));
    let south = positions.len() as u32 - 1;
    let at = |ring: u32, s: u32| 1 + (ring - 1) * segments + s % segments;
    let mut triangles = Vec::with_capacity((2 * segments * (rings - 1)) as usize);
    for s in 0..segments {
        triangles.push([0, at(1, s), at(1, s + 1)]);
        triangles.push([south, at(rings - 1, s + 1), at(rings - 1, s)]);
    }
    for ring in 1..rings - 1 {
        for s in 0..segments {
            let (a, b, c, d) = (
                at(ring, s),
                at(ring + 1, s),
                at(ring + 1, s + 1),
                at(ring, s + 1),
            );
            triangles.push([a, b, c]);
            triangles.push([a, c, d]);
        }
    }
    (positions, triangles)
}

/// A closed torus in the XZ plane, major radius 1 and the given minor radius: `segments` around
/// the ring and `segments / 2` (at least 3) around the tube.
pub fn torus(segments: u32, minor_radius: f32) -> Geometry {
    let tube = (segments / 2).max(3);
    let mut positions = Vec::with_capacity((segments * tube) as usize);
    for s in 0..segments {
        let around = TAU * s as f32 / segments as f32;
        let centre = Vec3::new(around.cos(), 0.0, -around.sin());
        for t in 0..tube {
            let phi = TAU * t as f32 / tube as f32;
            positions.push(
                centre * (1.0 + minor_radius * phi.cos()) + Vec3::Y * minor_radius * phi.sin(),
            );
        }
    }
    let at = |s: u32, t: u32| (s % segments) * tube + t % tube;
    let triangles = (0..segments)
        .flat_map(|s| {
            (0..tube).flat_map(move |t| {
                let (a, b, c, d) = (at(s, t), at(s + 1, t), at(s + 1, t + 1), at(s, t + 1));
                [[a, b, c], [a, c, d]]
            })
        })
        .collect();
    (positions, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    /// Every edge of a closed, consistently wound mesh is used once in each direction.
    fn assert_closed_and_oriented((positions, triangles): &Geometry) {
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for t in triangles {
            assert!(t.iter().all(|&v| (v as usize) < positions.len()));
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_default() += if a < b { 1 } else { -1 };
            }
        }
        assert!(
            edges.values().all(|&balance| balance == 0),
            "open or inconsistently wound"
        );
    }

    /// Outward winding: the signed volume (divergence theorem) is positive.
    fn signed_volume((positions, triangles): &Geometry) -> f32 {
        triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| positions[v as usize]);
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn closed_meshes_are_watertight_and_outward() {
        let cube = cube();
        assert_closed_and_oriented(&cube);
        assert!((signed_volume(&cube) - 8.0).abs() < 1e-5);
        let ball = sphere(64, false);
        assert_closed_and_oriented(&ball);
        assert_eq!(ball.1.len(), 2 * 64 * 31);
        let v = signed_volume(&ball);
        assert!(v > 4.0 && v < 4.0 * PI / 3.0, "volume {v}");
        let torus = torus(32, 0.3);
        assert_closed_and_oriented(&torus);
        assert!(signed_volume(&torus) > 0.0);
        assert_closed_and_oriented(&sphere(40, true));
    }

    #[test]
    fn plane_faces_up() {
        let (p, t) = plane();
        for tri in t {
            let [a, b, c] = tri.map(|v| p[v as usize]);
            assert!((b - a).cross(c - a).y > 0.0);
        }
    }
}
