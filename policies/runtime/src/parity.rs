//! What the parity checks with PyTorch share: `policies/tools/export.py` stores PyTorch's
//! outputs for a fixed input that both sides can make bit for bit.

use std::path::Path;

/// `export.py`'s `parity_input`: `x[i] = ((i · 2654435761) mod 2³²) / 2³² · 4 − 2`, as f32.
pub fn parity_input(len: usize) -> Vec<f32> {
    (0..len as u64)
        .map(|i| {
            ((i.wrapping_mul(2_654_435_761) % (1 << 32)) as f64 / 4_294_967_296.0 * 4.0 - 2.0)
                as f32
        })
        .collect()
}

/// A file of little-endian f32 numbers, as `export.py` writes them.
pub fn read_f32_file(path: &Path) -> std::io::Result<Vec<f32>> {
    Ok(std::fs::read(path)?
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_input_formula_is_export_py_s() {
        let x = parity_input(3);
        // i = 1: 2654435761 / 2^32 · 4 − 2.
        assert!((x[0] + 2.0).abs() < 1e-7);
        assert!((f64::from(x[1]) - (2_654_435_761.0 / 4_294_967_296.0 * 4.0 - 2.0)).abs() < 1e-6);
    }
}
