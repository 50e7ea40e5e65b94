//! Float32 arrays as NumPy `.npy` files (format version 1.0), so observations
//! can be inspected with NumPy and compared with SoundSpaces, or between builds.

use std::io::Write;
use std::path::Path;

use crate::error::AcousticsError;

/// Writes `data` (row-major, C order) with `shape` as a little-endian
/// float32 `.npy` file.
pub fn write_npy(path: &Path, shape: &[usize], data: &[f32]) -> Result<(), AcousticsError> {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "shape does not match data");
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let tuple = if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {tuple}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is a multiple of 64.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat(total.div_ceil(64) * 64 - total));
    header.push('\n');
    let mut bytes = Vec::with_capacity(10 + header.len() + data.len() * 4);
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    let io = |cause| AcousticsError::Write { path: path.to_path_buf(), cause };
    let mut f = std::fs::File::create(path).map_err(io)?;
    f.write_all(&bytes).map_err(io)
}

/// Reads a little-endian float32 `.npy` file in C order (as [`write_npy`] writes it, or
/// NumPy for such an array, format version 1.0): its shape and its values.
pub fn read_npy(path: &Path) -> Result<(Vec<usize>, Vec<f32>), AcousticsError> {
    let bad = |what: &str| AcousticsError::Npy { path: path.to_path_buf(), what: what.to_string() };
    let bytes =
        std::fs::read(path).map_err(|cause| AcousticsError::Read { path: path.to_path_buf(), cause })?;
    if bytes.len() < 10 || &bytes[..8] != b"\x93NUMPY\x01\x00" {
        return Err(bad("not a version 1.0 .npy file"));
    }
    let end = 10 + u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = bytes.get(10..end).ok_or_else(|| bad("truncated header"))?;
    let header = std::str::from_utf8(header).map_err(|_| bad("header is not text"))?;
    if !header.contains("'descr': '<f4'") || !header.contains("'fortran_order': False") {
        return Err(bad("not a little-endian float32 array in C order"));
    }
    let tuple = header
        .split_once("'shape': (")
        .and_then(|(_, rest)| rest.split_once(')'))
        .map(|(dims, _)| dims)
        .ok_or_else(|| bad("header has no shape"))?;
    let shape = tuple
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| d.parse::<usize>())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|_| bad("shape is not a tuple of sizes"))?;
    let data = &bytes[end..];
    if data.len() != 4 * shape.iter().product::<usize>() {
        return Err(bad("data length does not match the shape"));
    }
    let values = data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    Ok((shape, values))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_data_follows() {
        let dir = std::env::temp_dir().join(format!("mastavn-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.npy");
        write_npy(&p, &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        let b = std::fs::read(&p).unwrap();
        assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
        let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hl) % 64, 0);
        let header = std::str::from_utf8(&b[10..10 + hl]).unwrap();
        assert!(header.contains("'shape': (2, 3)") && header.ends_with('\n'));
        assert_eq!(f32::from_le_bytes(b[10 + hl + 20..10 + hl + 24].try_into().unwrap()), 6.0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn read_gives_back_what_write_wrote_and_names_what_is_wrong() {
        let dir = std::env::temp_dir().join(format!("mastavn-npy-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for shape in [vec![5], vec![2, 3], vec![65, 69, 2]] {
            let data: Vec<f32> = (0..shape.iter().product::<usize>()).map(|i| i as f32 * -0.25).collect();
            let p = dir.join("a.npy");
            write_npy(&p, &shape, &data).unwrap();
            let (got_shape, got) = read_npy(&p).unwrap();
            assert_eq!(got_shape, shape);
            assert_eq!(
                got.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                data.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            );
        }
        let p = dir.join("a.npy");
        let mut b = std::fs::read(&p).unwrap();
        b.pop();
        std::fs::write(&p, &b).unwrap();
        let e = read_npy(&p).unwrap_err().to_string();
        assert!(e.contains("does not match the shape"), "{e}");
        std::fs::write(&p, b"not npy at all").unwrap();
        let e = read_npy(&p).unwrap_err().to_string();
        assert!(e.contains("not a version 1.0 .npy file"), "{e}");
        let e = read_npy(&dir.join("missing.npy")).unwrap_err().to_string();
        assert!(e.starts_with("cannot read"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
