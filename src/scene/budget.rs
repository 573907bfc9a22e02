//! What loading allocates as it goes, reserved from the [`LoadBudget`] before each allocation that
//! grows with the input (decoded textures, glTF buffers, meshes, key frames, inverted meshes), so
//! that a scene too large for `--memory-limit` is refused, naming the field that asks for the
//! memory, before the memory is taken.

use super::{LoadBudget, Mesh, SceneError};
use std::path::Path;

const GIB: u64 = 1 << 30;
const MIB: u64 = 1 << 20;
const KIB: u64 = 1 << 10;

impl LoadBudget {
    /// The bytes not yet reserved.
    pub(crate) fn remaining(&self) -> u64 {
        self.limit.saturating_sub(self.used)
    }

    /// Reserves `bytes` for `what` (at `location` of `file`), or refuses them with an error there
    /// saying how much they are and how much the limit leaves.
    pub(crate) fn reserve(
        &mut self,
        file: &Path,
        location: impl Into<String>,
        what: &str,
        bytes: u64,
    ) -> Result<(), SceneError> {
        let remaining = self.remaining();
        if bytes > remaining {
            return Err(SceneError::new(
                file,
                location,
                format!(
                    "{what} would take {}, more than the {} that the memory limit of {} leaves \
                     (refused before taking it): raise --memory-limit or simplify the scene",
                    size(bytes),
                    size(remaining),
                    size(self.limit)
                ),
            ));
        }
        self.used += bytes;
        Ok(())
    }

    /// Gives back `bytes` reserved for memory that has been freed.
    pub(crate) fn release(&mut self, bytes: u64) {
        self.used = self.used.saturating_sub(bytes);
    }
}

/// `bytes` for a message: in GiB from a tenth of one, else in MiB from one, else in KiB.
pub(crate) fn size(bytes: u64) -> String {
    let (unit, name) = match bytes {
        b if b >= GIB / 10 => (GIB, "GiB"),
        b if b >= MIB => (MIB, "MiB"),
        _ => (KIB, "KiB"),
    };
    let decimals = if unit == GIB { 2 } else { 1 };
    format!("{:.*} {name}", decimals, bytes as f64 / unit as f64)
}

/// The bytes `count` elements of `slice`'s type take (`slice` only names the type, so that a
/// count follows the field's type if it changes).
pub(crate) fn bytes_of<T>(_slice: &[T], count: u64) -> u64 {
    count.saturating_mul(std::mem::size_of::<T>() as u64)
}

/// The size of the elements of the `Vec` that `field` picks out of a mesh.
fn field_size<T>(_field: fn(&Mesh) -> &Vec<T>) -> u64 {
    std::mem::size_of::<T>() as u64
}

/// What the positions and triangles of a mesh of `vertices` and `triangles` take.
pub(crate) fn geometry_bytes(vertices: u64, triangles: u64) -> u64 {
    (vertices.saturating_mul(field_size(|m| &m.positions)))
        .saturating_add(triangles.saturating_mul(field_size(|m| &m.triangles)))
}

/// What a mesh of `vertices` and `triangles` takes at most: its geometry with every per-triangle
/// attribute a mesh can carry (colour, material, corner normals and texture coordinates).
pub(crate) fn mesh_bytes(vertices: u64, triangles: u64) -> u64 {
    let attributes = field_size(|m| &m.triangle_colors)
        + field_size(|m| &m.surface.triangle_materials)
        + field_size(|m| &m.surface.corner_normals)
        + field_size(|m| &m.surface.corner_uvs);
    geometry_bytes(vertices, triangles).saturating_add(triangles.saturating_mul(attributes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reservation_beyond_what_is_left_is_refused_naming_its_field() {
        let mut budget = LoadBudget::new(10 * MIB);
        let file = Path::new("s.gltf");
        budget
            .reserve(file, "buffers[0]", "reading it", 6 * MIB)
            .unwrap();
        assert_eq!(budget.remaining(), 4 * MIB);
        let refused = budget
            .reserve(file, "images[1]", "decoding it", 5 * MIB)
            .unwrap_err();
        assert_eq!(refused.location, "images[1]");
        assert!(
            refused.message.starts_with(
                "decoding it would take 5.0 MiB, more than the 4.0 MiB that the memory limit of \
                 10.0 MiB leaves"
            ),
            "{}",
            refused.message
        );
        budget.release(6 * MIB);
        budget
            .reserve(file, "images[1]", "decoding it", 5 * MIB)
            .unwrap();
        assert_eq!(size(3 * GIB / 2), "1.50 GiB");
        assert_eq!(size(1536), "1.5 KiB");
        assert_eq!(bytes_of(&[0u64; 0], 3), 24);
        // Positions and triangles of 12 bytes, colours 12, materials 4, normals 36, UVs 24.
        assert_eq!(mesh_bytes(1, 0), 12);
        assert_eq!(geometry_bytes(1, 1), 12 + 12);
        assert_eq!(mesh_bytes(0, 1), 12 + 12 + 4 + 36 + 24);
    }
}
