//! Moving data without arithmetic: the transpose of the last two dimensions.

/// Copies an [outer, rows, cols] block set transposed into [outer, cols, rows].
pub(crate) fn transpose_last2_into(src: &[f32], dst: &mut [f32], rows: usize, cols: usize, add: bool) {
    if rows * cols == 0 {
        return;
    }
    for (s, d) in src.chunks_exact(rows * cols).zip(dst.chunks_exact_mut(rows * cols)) {
        for i in 0..rows {
            for j in 0..cols {
                if add {
                    d[j * rows + i] += s[i * cols + j];
                } else {
                    d[j * rows + i] = s[i * cols + j];
                }
            }
        }
    }
}
