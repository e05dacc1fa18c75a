//! CPU-side triangle meshes.

use crate::RenderError;

/// An indexed triangle mesh in its own frame, in metres.
///
/// Triangles are counter-clockwise seen from the side their outward normal points to
/// (right-hand rule), which is the side back-face culling keeps.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions, metres, mesh frame.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals, mesh frame (one per position).
    pub normals: Vec<[f32; 3]>,
    /// Texture coordinates (one per position); textures repeat outside 0..1.
    pub uvs: Vec<[f32; 2]>,
    /// Three indices per triangle.
    pub indices: Vec<u32>,
}

impl Mesh {
    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    /// Checks attribute lengths, index range and finiteness.
    pub fn validate(&self) -> Result<(), RenderError> {
        let n = self.positions.len();
        if self.normals.len() != n || self.uvs.len() != n {
            return Err(RenderError::InvalidMesh(format!(
                "{} positions but {} normals and {} uvs (all three must match)",
                n,
                self.normals.len(),
                self.uvs.len()
            )));
        }
        if n > u32::MAX as usize {
            return Err(RenderError::InvalidMesh(format!(
                "{n} vertices do not fit u32 indices"
            )));
        }
        if !self.indices.len().is_multiple_of(3) {
            return Err(RenderError::InvalidMesh(format!(
                "{} indices is not a whole number of triangles",
                self.indices.len()
            )));
        }
        if let Some((at, &i)) = self
            .indices
            .iter()
            .enumerate()
            .find(|&(_, &i)| i as usize >= n)
        {
            return Err(RenderError::InvalidMesh(format!(
                "index {i} at position {at} is out of range ({n} vertices)"
            )));
        }
        let finite3 = |v: &[f32; 3]| v.iter().all(|c| c.is_finite());
        if let Some(at) = self.positions.iter().position(|p| !finite3(p)) {
            return Err(RenderError::InvalidMesh(format!(
                "position {at} is not finite: {:?}",
                self.positions[at]
            )));
        }
        if let Some(at) = self.normals.iter().position(|p| !finite3(p)) {
            return Err(RenderError::InvalidMesh(format!(
                "normal {at} is not finite: {:?}",
                self.normals[at]
            )));
        }
        if let Some(at) = self
            .uvs
            .iter()
            .position(|uv| !uv.iter().all(|c| c.is_finite()))
        {
            return Err(RenderError::InvalidMesh(format!(
                "uv {at} is not finite: {:?}",
                self.uvs[at]
            )));
        }
        Ok(())
    }

    /// Appends `other`, offsetting its indices.
    pub fn append(&mut self, other: &Mesh) {
        let base = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.normals.extend_from_slice(&other.normals);
        self.uvs.extend_from_slice(&other.uvs);
        self.indices.extend(other.indices.iter().map(|i| i + base));
    }

    /// Moves every vertex by `offset_m` (mesh frame, metres).
    pub fn translated(mut self, offset_m: [f32; 3]) -> Mesh {
        for p in &mut self.positions {
            for (c, o) in p.iter_mut().zip(offset_m) {
                *c += o;
            }
        }
        self
    }

    /// Interleaved GPU vertices (position, normal, uv).
    pub(crate) fn interleaved(&self) -> Vec<GpuVertex> {
        self.positions
            .iter()
            .zip(&self.normals)
            .zip(&self.uvs)
            .map(|((&position, &normal), &uv)| GpuVertex {
                position,
                normal,
                uv,
            })
            .collect()
    }
}

/// One interleaved vertex as the shader reads it (32 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct GpuVertex {
    pub position: [f32; 3],
    pub normal: [f32; 3],
    pub uv: [f32; 2],
}

#[cfg(test)]
mod tests {
    use super::*;

    fn triangle() -> Mesh {
        Mesh {
            positions: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            normals: vec![[0.0, 0.0, 1.0]; 3],
            uvs: vec![[0.0; 2]; 3],
            indices: vec![0, 1, 2],
        }
    }

    #[test]
    fn validation_names_the_problem() {
        assert!(triangle().validate().is_ok());
        let mut m = triangle();
        m.indices[2] = 3;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("index 3 at position 2 is out of range"), "{e}");
        let mut m = triangle();
        m.normals.pop();
        assert!(m.validate().unwrap_err().to_string().contains("2 normals"));
        let mut m = triangle();
        m.indices.pop();
        assert!(m.validate().is_err());
        let mut m = triangle();
        m.positions[1][0] = f32::NAN;
        assert!(m.validate().unwrap_err().to_string().contains("not finite"));
    }

    #[test]
    fn append_offsets_indices() {
        let mut m = triangle();
        m.append(&triangle());
        assert_eq!(m.indices, vec![0, 1, 2, 3, 4, 5]);
        assert!(m.validate().is_ok());
    }
}
