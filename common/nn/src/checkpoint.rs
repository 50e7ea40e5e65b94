//! Checkpoints as standard [safetensors] files: every parameter of a [`ParamStore`] under
//! its name, optionally the [`Adam`] state, and caller metadata (update count, env steps,
//! weight version, config hash, model name, ...) in the header's `__metadata__` map.
//!
//! Layout of a file written by [`save`] (any safetensors reader can open it):
//! - tensor `<name>`: the value of parameter `<name>`, dtype `F32`, its shape (`[]` for a
//!   scalar);
//! - tensors [`ADAM_M_PREFIX`]`<name>` and [`ADAM_V_PREFIX`]`<name>`: Adam's first and second
//!   moments of that parameter, same shape, present only when Adam state was saved;
//! - `__metadata__`: the caller's map, plus [`FORMAT_KEY`] = [`FORMAT_VERSION`] and, with
//!   Adam state, [`ADAM_STEP_KEY`] = the step count in decimal. Keys and parameter names
//!   beginning with [`RESERVED_PREFIX`] (`"__"`) belong to the format and are refused on save.
//!
//! Tensors are written sorted by name and the header's JSON keys are sorted, so equal
//! contents give byte-identical files. [`save`] is atomic: it writes `<path>.tmp` in the
//! same directory, fsyncs it, renames it over `<path>` and fsyncs the directory; on any
//! error the old `<path>` is untouched and the temporary file is removed.
//!
//! [`load`] fills a store built by the model's constructor. It checks the whole file first
//! (structure, every expected name present, no unexpected name, F32, equal shapes, Adam
//! state complete when asked for) and only then copies, so on any error nothing is modified.
//! Gradients are left as they are.
//!
//! ```
//! use std::collections::BTreeMap;
//! use mastavn_nn::{checkpoint, ParamStore, Tensor};
//! let dir = std::env::temp_dir().join(format!("mastavn-ckpt-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("model.safetensors");
//! let mut store = ParamStore::new();
//! store.insert("head.w", Tensor::from_vec(&[2], vec![1.5, -2.0]).unwrap()).unwrap();
//! let meta = BTreeMap::from([("updates".to_string(), "12".to_string())]);
//! checkpoint::save(&path, &store, None, &meta).unwrap();
//!
//! let mut fresh = ParamStore::new();
//! let w = fresh.insert("head.w", Tensor::zeros(&[2]).unwrap()).unwrap();
//! let info = checkpoint::load(&path, &mut fresh, None).unwrap();
//! assert_eq!(fresh.value(w).data(), &[1.5, -2.0]);
//! assert_eq!(info.metadata, meta);
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```
//!
//! [safetensors]: https://github.com/huggingface/safetensors

use std::collections::{BTreeMap, HashMap};
use std::fs::{self, File};
use std::io::{self, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use safetensors::tensor::Metadata as HeaderMetadata;
use safetensors::{Dtype, SafeTensors};
use thiserror::Error;

use crate::optim::Adam;
use crate::params::{ParamId, ParamStore};

/// Caller metadata stored in the safetensors `__metadata__` map (string to string).
pub type Metadata = BTreeMap<String, String>;

/// Names and metadata keys beginning with this belong to the checkpoint format.
pub const RESERVED_PREFIX: &str = "__";
/// Prefix of the tensor holding Adam's first moment of a parameter: `__adam.m.<name>`.
pub const ADAM_M_PREFIX: &str = "__adam.m.";
/// Prefix of the tensor holding Adam's second moment of a parameter: `__adam.v.<name>`.
pub const ADAM_V_PREFIX: &str = "__adam.v.";
/// Metadata key of Adam's step count (decimal), present only with Adam state.
pub const ADAM_STEP_KEY: &str = "__adam.step";
/// Metadata key naming the layout version.
pub const FORMAT_KEY: &str = "__format";
/// The layout written by this version of the crate.
pub const FORMAT_VERSION: &str = "mastavn-nn/1";

/// Largest header a reader accepts (as the safetensors crate: 100 MB).
const MAX_HEADER: u64 = 100_000_000;

/// What can go wrong saving or loading a checkpoint. Every variant that concerns a file
/// names it (`<memory>` for byte buffers).
#[derive(Debug, Error)]
pub enum CheckpointError {
    /// The operating system refused a read, write, sync or rename.
    #[error("{}: cannot {action}: {source}", .path.display())]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// What was attempted, in words ("read", "create temporary file", ...).
        action: &'static str,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// Not a safetensors file, or a truncated or otherwise damaged one.
    #[error("{}: not a valid safetensors checkpoint: {reason}", .path.display())]
    Corrupt {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A parameter of the store that the file does not hold.
    #[error("{}: parameter {name:?} is missing from the file", .path.display())]
    MissingParam {
        /// The file concerned.
        path: PathBuf,
        /// The parameter's name.
        name: String,
    },
    /// A tensor in the file that names no parameter of the store.
    #[error("{}: tensor {name:?} matches no parameter of the model", .path.display())]
    UnexpectedTensor {
        /// The file concerned.
        path: PathBuf,
        /// The tensor's key in the file.
        name: String,
    },
    /// A tensor whose shape differs from its parameter's.
    #[error("{}: tensor {name:?} has shape {found:?} in the file but the model expects {expected:?}", .path.display())]
    ShapeMismatch {
        /// The file concerned.
        path: PathBuf,
        /// The tensor's key in the file.
        name: String,
        /// The parameter's shape in the store.
        expected: Vec<usize>,
        /// The shape in the file.
        found: Vec<usize>,
    },
    /// A tensor stored with a dtype other than F32.
    #[error("{}: tensor {name:?} has dtype {dtype}, expected F32", .path.display())]
    Dtype {
        /// The file concerned.
        path: PathBuf,
        /// The tensor's key in the file.
        name: String,
        /// The dtype found, as safetensors names it.
        dtype: String,
    },
    /// Adam state asked for but absent, or present only in part.
    #[error("{}: Adam state {what}", .path.display())]
    AdamState {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong, in words.
        what: String,
    },
    /// A reserved metadata entry whose value cannot be read.
    #[error("{}: metadata {key:?} = {value:?} is invalid", .path.display())]
    BadMetadata {
        /// The file concerned.
        path: PathBuf,
        /// The key.
        key: String,
        /// The value found.
        value: String,
    },
    /// A parameter name or metadata key that uses the [`RESERVED_PREFIX`].
    #[error(
        "{key:?} is reserved: names and metadata keys beginning with \"__\" belong to the checkpoint format"
    )]
    Reserved {
        /// The offending name or key.
        key: String,
    },
    /// An optimiser whose moments do not fit the store (built for another model).
    #[error("the Adam state does not fit the parameter store: {0}")]
    AdamMismatch(String),
}

/// Result alias of this module.
pub type Result<T, E = CheckpointError> = std::result::Result<T, E>;

/// What a checkpoint says besides the tensors.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CheckpointInfo {
    /// The caller's metadata, as given to [`save`] (reserved keys removed).
    pub metadata: Metadata,
    /// Adam's step count, if the file holds Adam state.
    pub adam_step: Option<u64>,
}

/// Writes `store` (and `adam`'s state, if given) with `metadata` to `path`, atomically
/// (see the module docs). Fails without touching `path` on a reserved name or key, an
/// optimiser that does not fit the store, or any I/O error.
pub fn save(path: &Path, store: &ParamStore, adam: Option<&Adam>, metadata: &Metadata) -> Result<()> {
    let plan = SavePlan::new(store, adam, metadata)?;
    write_atomic(path, |w| plan.write(w))
}

/// The bytes [`save`] would write: a complete safetensors file in memory (for sending
/// weights over a channel).
pub fn to_bytes(store: &ParamStore, adam: Option<&Adam>, metadata: &Metadata) -> Result<Vec<u8>> {
    let plan = SavePlan::new(store, adam, metadata)?;
    let mut buf = Vec::with_capacity(plan.total_len());
    plan.write(&mut buf).expect("writing to a Vec cannot fail");
    Ok(buf)
}

/// Reads `path` into `store`, and Adam state into `adam` if given (then the file must hold
/// it). Validates everything before modifying anything; see the module docs.
pub fn load(path: &Path, store: &mut ParamStore, adam: Option<&mut Adam>) -> Result<CheckpointInfo> {
    let bytes = fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        action: "read",
        source,
    })?;
    load_impl(&bytes, path, store, adam)
}

/// [`load`] from a complete safetensors file in memory (errors name `<memory>`).
pub fn from_bytes(bytes: &[u8], store: &mut ParamStore, adam: Option<&mut Adam>) -> Result<CheckpointInfo> {
    load_impl(bytes, Path::new("<memory>"), store, adam)
}

/// Reads only the header of `path`: metadata and Adam step, without loading tensors.
/// Checks the header's structure and that the file's length matches it, not the data.
pub fn read_info(path: &Path) -> Result<CheckpointInfo> {
    let io_err = |action, source| CheckpointError::Io { path: path.to_path_buf(), action, source };
    let corrupt = |reason: String| CheckpointError::Corrupt { path: path.to_path_buf(), reason };
    let mut file = File::open(path).map_err(|e| io_err("open", e))?;
    let file_len = file.metadata().map_err(|e| io_err("stat", e))?.len();
    let mut len_bytes = [0u8; 8];
    file.read_exact(&mut len_bytes)
        .map_err(|_| corrupt(format!("{file_len} bytes, too short for a header")))?;
    let n = u64::from_le_bytes(len_bytes);
    if n > MAX_HEADER || 8 + n > file_len {
        return Err(corrupt(format!("header length {n} does not fit a file of {file_len} bytes")));
    }
    let mut header = vec![0u8; n as usize];
    file.read_exact(&mut header).map_err(|e| io_err("read", e))?;
    let parsed: HeaderMetadata =
        serde_json::from_slice(&header).map_err(|e| corrupt(format!("header: {e}")))?;
    if 8 + n + parsed.data_len() as u64 != file_len {
        return Err(corrupt(format!(
            "header describes {} data bytes but the file has {}",
            parsed.data_len(),
            file_len - 8 - n
        )));
    }
    info_from_header(path, parsed.metadata().as_ref())
}

/// Everything [`save`] writes, with the data still borrowed from the store and optimiser.
struct SavePlan<'a> {
    /// (key, shape, data), sorted by key.
    tensors: Vec<(String, &'a [usize], &'a [f32])>,
    /// The complete header, padded with spaces to a multiple of 8 bytes.
    header: Vec<u8>,
}

impl<'a> SavePlan<'a> {
    fn new(store: &'a ParamStore, adam: Option<&'a Adam>, metadata: &Metadata) -> Result<Self> {
        for key in metadata.keys() {
            if key.starts_with(RESERVED_PREFIX) {
                return Err(CheckpointError::Reserved { key: key.clone() });
            }
        }
        let mut tensors = Vec::with_capacity(store.len() * if adam.is_some() { 3 } else { 1 });
        for id in store.ids() {
            let name = store.name(id);
            if name.starts_with(RESERVED_PREFIX) {
                return Err(CheckpointError::Reserved { key: name.to_string() });
            }
            let value = store.value(id);
            tensors.push((name.to_string(), value.dims(), value.data()));
        }
        let mut meta: BTreeMap<String, String> = metadata.clone();
        meta.insert(FORMAT_KEY.to_string(), FORMAT_VERSION.to_string());
        if let Some(adam) = adam {
            check_adam_fits(adam, store)?;
            let (m, v) = adam.moments();
            for id in store.ids() {
                let (name, dims) = (store.name(id), store.value(id).dims());
                tensors.push((format!("{ADAM_M_PREFIX}{name}"), dims, &m[id.index()]));
                tensors.push((format!("{ADAM_V_PREFIX}{name}"), dims, &v[id.index()]));
            }
            meta.insert(ADAM_STEP_KEY.to_string(), adam.steps().to_string());
        }
        tensors.sort_by(|a, b| a.0.cmp(&b.0));

        // The header: a JSON object with sorted keys ("__metadata__" sorts before every
        // parameter name, which cannot begin with "__").
        let mut header = serde_json::Map::new();
        header.insert("__metadata__".into(), serde_json::to_value(&meta).expect("strings serialise"));
        let mut offset = 0usize;
        for (key, dims, data) in &tensors {
            let end = offset + 4 * data.len();
            let info = serde_json::json!({ "dtype": "F32", "shape": dims, "data_offsets": [offset, end] });
            header.insert(key.clone(), info);
            offset = end;
        }
        let mut header = serde_json::to_vec(&serde_json::Value::Object(header)).expect("JSON serialises");
        header.resize(header.len().next_multiple_of(8), b' ');
        Ok(SavePlan { tensors, header })
    }

    fn total_len(&self) -> usize {
        8 + self.header.len() + self.tensors.iter().map(|t| 4 * t.2.len()).sum::<usize>()
    }

    fn write(&self, w: &mut impl Write) -> io::Result<()> {
        w.write_all(&(self.header.len() as u64).to_le_bytes())?;
        w.write_all(&self.header)?;
        let mut chunk = Vec::with_capacity(4 * 4096);
        for (_, _, data) in &self.tensors {
            for block in data.chunks(4096) {
                chunk.clear();
                chunk.extend(block.iter().flat_map(|x| x.to_le_bytes()));
                w.write_all(&chunk)?;
            }
        }
        Ok(())
    }
}

/// Checks that `adam`'s moments have one buffer per parameter of `store`, of its size.
fn check_adam_fits(adam: &Adam, store: &ParamStore) -> Result<()> {
    let (m, v) = adam.moments();
    if m.len() != store.len() || v.len() != store.len() {
        return Err(CheckpointError::AdamMismatch(format!(
            "{} moment buffers for {} parameters",
            m.len(),
            store.len()
        )));
    }
    for id in store.ids() {
        let numel = store.value(id).numel();
        let (lm, lv) = (m[id.index()].len(), v[id.index()].len());
        if lm != numel || lv != numel {
            return Err(CheckpointError::AdamMismatch(format!(
                "parameter {:?} has {numel} elements, moments {lm} and {lv}",
                store.name(id)
            )));
        }
    }
    Ok(())
}

/// Splits the header metadata into the caller's map and the Adam step.
fn info_from_header(path: &Path, meta: Option<&HashMap<String, String>>) -> Result<CheckpointInfo> {
    let mut info = CheckpointInfo { metadata: Metadata::new(), adam_step: None };
    for (key, value) in meta.into_iter().flatten() {
        if key == ADAM_STEP_KEY {
            let step = value.parse().map_err(|_| CheckpointError::BadMetadata {
                path: path.to_path_buf(),
                key: key.clone(),
                value: value.clone(),
            })?;
            info.adam_step = Some(step);
        } else if !key.starts_with(RESERVED_PREFIX) {
            info.metadata.insert(key.clone(), value.clone());
        }
    }
    Ok(info)
}

fn load_impl(
    bytes: &[u8],
    path: &Path,
    store: &mut ParamStore,
    adam: Option<&mut Adam>,
) -> Result<CheckpointInfo> {
    let err_path = || path.to_path_buf();
    let (header_len, header) = SafeTensors::read_metadata(bytes)
        .map_err(|e| CheckpointError::Corrupt { path: err_path(), reason: e.to_string() })?;
    let data = &bytes[8 + header_len..];
    let info = info_from_header(path, header.metadata().as_ref())?;

    // Every tensor's key must be a parameter name, or an Adam moment of one.
    let mut keys: Vec<String> = header.offset_keys();
    keys.sort_unstable();
    let mut adam_tensors = 0usize;
    for key in keys.iter().map(String::as_str) {
        let param = key.strip_prefix(ADAM_M_PREFIX).or_else(|| key.strip_prefix(ADAM_V_PREFIX));
        if param.is_some() {
            adam_tensors += 1;
        }
        if store.id(param.unwrap_or(key)).is_err() {
            return Err(CheckpointError::UnexpectedTensor { path: err_path(), name: key.to_string() });
        }
    }
    let has_adam = adam_tensors > 0 || info.adam_step.is_some();
    if has_adam && (adam_tensors != 2 * store.len() || info.adam_step.is_none()) {
        let what = format!(
            "is incomplete: {adam_tensors} moment tensors for {} parameters, step {}",
            store.len(),
            if info.adam_step.is_some() { "present" } else { "missing" }
        );
        return Err(CheckpointError::AdamState { path: err_path(), what });
    }
    if adam.is_some() && !has_adam {
        return Err(CheckpointError::AdamState { path: err_path(), what: "is not in the file".into() });
    }
    if let Some(adam) = adam.as_deref() {
        check_adam_fits(adam, store)?;
    }

    // Every parameter (and its moments, when present) with the right dtype and shape.
    let checked = |key: &str, id: ParamId| -> Result<&[u8]> {
        let info = header
            .info(key)
            .ok_or_else(|| CheckpointError::MissingParam { path: err_path(), name: key.to_string() })?;
        if info.dtype != Dtype::F32 {
            let dtype = format!("{:?}", info.dtype);
            return Err(CheckpointError::Dtype { path: err_path(), name: key.to_string(), dtype });
        }
        let expected = store.value(id).dims();
        if info.shape != expected {
            return Err(CheckpointError::ShapeMismatch {
                path: err_path(),
                name: key.to_string(),
                expected: expected.to_vec(),
                found: info.shape.clone(),
            });
        }
        // `read_metadata` checked that the offsets tile the data exactly.
        let (start, end) = info.data_offsets;
        Ok(&data[start..end])
    };
    let mut values = Vec::with_capacity(store.len());
    let mut moments = Vec::new();
    for id in store.ids() {
        let name = store.name(id);
        values.push(checked(name, id)?);
        if has_adam {
            let m = checked(&format!("{ADAM_M_PREFIX}{name}"), id)?;
            let v = checked(&format!("{ADAM_V_PREFIX}{name}"), id)?;
            moments.push((m, v));
        }
    }

    // Valid: copy. Adam first, since `load_state` is the only step that reports errors
    // (it cannot fail here: the fit was checked above).
    if let (Some(adam), Some(step)) = (adam, info.adam_step) {
        let (m, v): (Vec<Vec<f32>>, Vec<Vec<f32>>) =
            moments.iter().map(|(m, v)| (decode(m), decode(v))).unzip();
        adam.load_state(step, m, v).map_err(|e| CheckpointError::AdamMismatch(e.to_string()))?;
    }
    let ids: Vec<ParamId> = store.ids().collect();
    for (id, bytes) in ids.into_iter().zip(values) {
        for (dst, src) in store.value_mut(id).data_mut().iter_mut().zip(bytes.chunks_exact(4)) {
            *dst = f32::from_le_bytes(src.try_into().expect("4 bytes"));
        }
    }
    Ok(info)
}

/// Little-endian f32 bytes to values.
fn decode(bytes: &[u8]) -> Vec<f32> {
    bytes.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect()
}

/// The temporary file beside `path`: its file name with `.tmp` appended.
fn temp_path(path: &Path) -> Option<PathBuf> {
    let mut name = path.file_name()?.to_os_string();
    name.push(".tmp");
    Some(path.with_file_name(name))
}

/// Writes `path` atomically: `body` writes into `<path>.tmp`, which is flushed, fsynced
/// and renamed over `path`; then the directory is fsynced (best effort). On any error the
/// temporary file is removed and `path` is untouched.
fn write_atomic(path: &Path, body: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>) -> Result<()> {
    let io_err = |p: &Path, action, source| CheckpointError::Io { path: p.to_path_buf(), action, source };
    let tmp = temp_path(path).ok_or_else(|| {
        io_err(path, "name a file", io::Error::new(io::ErrorKind::InvalidInput, "the path has no file name"))
    })?;
    let file = File::create(&tmp).map_err(|e| io_err(&tmp, "create temporary file", e))?;
    let result = (|| {
        let mut w = BufWriter::with_capacity(1 << 20, file);
        body(&mut w).map_err(|e| io_err(&tmp, "write temporary file", e))?;
        let file = w.into_inner().map_err(|e| io_err(&tmp, "write temporary file", e.into_error()))?;
        file.sync_all().map_err(|e| io_err(&tmp, "sync temporary file", e))?;
        drop(file);
        fs::rename(&tmp, path).map_err(|e| io_err(path, "replace the file with its temporary file", e))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
        return result;
    }
    // Make the rename itself durable; the new file is already in place, so a failure here
    // is not reported.
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::AdamConfig;
    use crate::tensor::Tensor;

    /// A fresh directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            use std::sync::atomic::{AtomicUsize, Ordering};
            static N: AtomicUsize = AtomicUsize::new(0);
            let n = N.fetch_add(1, Ordering::Relaxed);
            let dir = std::env::temp_dir().join(format!("mastavn-nn-ckpt-{tag}-{}-{n}", std::process::id()));
            let _ = fs::remove_dir_all(&dir);
            fs::create_dir_all(&dir).unwrap();
            TempDir(dir)
        }

        fn join(&self, name: &str) -> PathBuf {
            self.0.join(name)
        }

        fn entries(&self) -> Vec<String> {
            let mut v: Vec<String> = fs::read_dir(&self.0)
                .unwrap()
                .map(|e| e.unwrap().file_name().into_string().unwrap())
                .collect();
            v.sort();
            v
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    /// A small model: a matrix, a vector and a scalar, with values that include the
    /// awkward bit patterns (negative zero, subnormal, infinities, NaN with a payload).
    fn model(seed: f32) -> ParamStore {
        let mut s = ParamStore::new();
        let w: Vec<f32> = (0..6).map(|i| seed * (i as f32 - 2.5) / 3.0).collect();
        s.insert("enc.w", Tensor::from_vec(&[2, 3], w).unwrap()).unwrap();
        let odd =
            vec![-0.0, f32::from_bits(1), f32::INFINITY, f32::NEG_INFINITY, f32::from_bits(0x7fc0_1234)];
        s.insert("enc.b", Tensor::from_vec(&[5], odd).unwrap()).unwrap();
        s.insert("temperature", Tensor::scalar(seed)).unwrap();
        s
    }

    /// The same layout as [`model`], zero-filled (what a model constructor would build).
    fn blank() -> ParamStore {
        let mut s = ParamStore::new();
        s.insert("enc.w", Tensor::zeros(&[2, 3]).unwrap()).unwrap();
        s.insert("enc.b", Tensor::zeros(&[5]).unwrap()).unwrap();
        s.insert("temperature", Tensor::scalar(0.0)).unwrap();
        s
    }

    fn bits(s: &ParamStore) -> Vec<Vec<u32>> {
        s.ids().map(|id| s.value(id).data().iter().map(|x| x.to_bits()).collect()).collect()
    }

    /// An optimiser after `steps` steps on `store` (which they modify).
    fn adam_after(steps: usize, store: &mut ParamStore) -> Adam {
        let mut adam = Adam::new(AdamConfig::default(), store);
        for step in 0..steps {
            for id in store.ids().collect::<Vec<_>>() {
                let g = store.grad_mut(id);
                g.data_mut().iter_mut().enumerate().for_each(|(i, x)| *x = (i + step) as f32 * 0.1 - 0.2);
            }
            adam.step(store).unwrap();
        }
        adam
    }

    fn trained_adam(store: &mut ParamStore) -> Adam {
        adam_after(3, store)
    }

    fn meta() -> Metadata {
        [("updates", "42"), ("env_steps", "123456"), ("weight_version", "7"), ("model", "mast-small")]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn round_trip_is_bit_identical_with_metadata_and_adam_state() {
        let dir = TempDir::new("roundtrip");
        let path = dir.join("ckpt.safetensors");
        let mut src = model(1.5);
        let adam = adam_after(4, &mut src);
        save(&path, &src, Some(&adam), &meta()).unwrap();
        assert_eq!(dir.entries(), vec!["ckpt.safetensors"], "no temporary file left");

        let mut dst = blank();
        let mut adam2 = Adam::new(AdamConfig::default(), &dst);
        let info = load(&path, &mut dst, Some(&mut adam2)).unwrap();
        assert_eq!(bits(&dst), bits(&src));
        assert_eq!(info, CheckpointInfo { metadata: meta(), adam_step: Some(4) });
        assert_eq!(adam2.steps(), 4);
        assert_eq!(adam2.moments(), adam.moments());
        assert_eq!(read_info(&path).unwrap(), info);

        // Restored optimisers continue identically.
        let (mut a, mut b) = (adam, adam2);
        let w = src.id("enc.w").unwrap();
        let before = src.value(w).clone();
        for id in src.ids().collect::<Vec<_>>() {
            src.grad_mut(id).data_mut().fill(0.3);
            dst.grad_mut(id).data_mut().fill(0.3);
        }
        a.step(&mut src).unwrap();
        b.step(&mut dst).unwrap();
        // NaN entries compare unequal; compare the finite parameter.
        assert_eq!(src.value(w), dst.value(w));
        assert_ne!(src.value(w), &before);
    }

    #[test]
    fn weights_only_round_trip_and_adam_state_is_optional_on_load() {
        let dir = TempDir::new("weights");
        let path = dir.join("w.safetensors");
        let mut src = model(2.0);
        let adam = trained_adam(&mut src);
        // With Adam state in the file, a weights-only load ignores it.
        save(&path, &src, Some(&adam), &Metadata::new()).unwrap();
        let mut dst = blank();
        let info = load(&path, &mut dst, None).unwrap();
        assert_eq!(bits(&dst), bits(&src));
        assert_eq!(info.metadata, Metadata::new());
        // Without Adam state in the file, asking for it fails and changes nothing.
        save(&path, &src, None, &meta()).unwrap();
        let mut dst = blank();
        let mut adam2 = Adam::new(AdamConfig::default(), &dst);
        let err = load(&path, &mut dst, Some(&mut adam2)).unwrap_err();
        assert!(matches!(err, CheckpointError::AdamState { .. }), "{err}");
        assert_eq!(bits(&dst), bits(&blank()));
        assert_eq!(adam2.steps(), 0);
        assert_eq!(load(&path, &mut dst, None).unwrap().adam_step, None);
    }

    #[test]
    fn files_are_deterministic_and_readable_by_the_safetensors_crate() {
        let mut src = model(0.5);
        let adam = trained_adam(&mut src);
        let a = to_bytes(&src, Some(&adam), &meta()).unwrap();
        let b = to_bytes(&src, Some(&adam), &meta()).unwrap();
        assert_eq!(a, b);
        // Independent of insertion order.
        let mut reversed = ParamStore::new();
        for id in src.ids().collect::<Vec<_>>().into_iter().rev() {
            reversed.insert(src.name(id), src.value(id).clone()).unwrap();
        }
        assert_eq!(to_bytes(&reversed, None, &meta()).unwrap(), to_bytes(&src, None, &meta()).unwrap());
        let header_len = u64::from_le_bytes(a[..8].try_into().unwrap()) as usize;
        assert_eq!(header_len % 8, 0, "header padded to 8 bytes");
        let st = SafeTensors::deserialize(&a).unwrap();
        let mut names = st.names();
        names.sort_unstable();
        assert_eq!(
            names,
            [
                "__adam.m.enc.b",
                "__adam.m.enc.w",
                "__adam.m.temperature",
                "__adam.v.enc.b",
                "__adam.v.enc.w",
                "__adam.v.temperature",
                "enc.b",
                "enc.w",
                "temperature"
            ]
        );
        let w = st.tensor("enc.w").unwrap();
        assert_eq!((w.dtype(), w.shape()), (Dtype::F32, &[2usize, 3][..]));
        assert_eq!(decode(w.data()), src.value(src.id("enc.w").unwrap()).data());
        assert_eq!(st.tensor("temperature").unwrap().shape(), &[] as &[usize]);
        // Little-endian IEEE 754, as the format requires: −0.0 is 00 00 00 80.
        let fresh = to_bytes(&model(0.5), None, &Metadata::new()).unwrap();
        let fresh = SafeTensors::deserialize(&fresh).unwrap();
        assert_eq!(&fresh.tensor("enc.b").unwrap().data()[..8], &[0, 0, 0, 0x80, 1, 0, 0, 0]);
        let (_, header) = SafeTensors::read_metadata(&a).unwrap();
        let md = header.metadata().clone().unwrap();
        assert_eq!(md.get("updates").map(String::as_str), Some("42"));
        assert_eq!(md.get(FORMAT_KEY).map(String::as_str), Some(FORMAT_VERSION));
        assert_eq!(md.get(ADAM_STEP_KEY).map(String::as_str), Some("3"));
        // And a file the safetensors crate writes loads here.
        let foreign = safetensors::serialize(
            [
                ("enc.w", st.tensor("enc.w").unwrap()),
                ("enc.b", st.tensor("enc.b").unwrap()),
                ("temperature", st.tensor("temperature").unwrap()),
            ],
            None,
        )
        .unwrap();
        let mut dst = blank();
        assert_eq!(from_bytes(&foreign, &mut dst, None).unwrap().metadata, Metadata::new());
        assert_eq!(bits(&dst), bits(&src));
    }

    /// Saves `src`, tries to load into `dst`, and checks that the error matches and that
    /// `dst` is unchanged.
    fn load_fails(src: &ParamStore, mut dst: ParamStore) -> CheckpointError {
        let bytes = to_bytes(src, None, &Metadata::new()).unwrap();
        let before = bits(&dst);
        let err = from_bytes(&bytes, &mut dst, None).unwrap_err();
        assert_eq!(bits(&dst), before, "store modified by a failed load");
        err
    }

    #[test]
    fn wrong_shape_names_the_parameter_and_both_shapes_and_changes_nothing() {
        let mut dst = ParamStore::new();
        dst.insert("enc.w", Tensor::full(&[3, 2], 9.0).unwrap()).unwrap();
        dst.insert("enc.b", Tensor::full(&[5], 9.0).unwrap()).unwrap();
        dst.insert("temperature", Tensor::scalar(9.0)).unwrap();
        let err = load_fails(&model(1.0), dst);
        match &err {
            CheckpointError::ShapeMismatch { name, expected, found, .. } => {
                assert_eq!((name.as_str(), &expected[..], &found[..]), ("enc.w", &[3, 2][..], &[2, 3][..]));
            }
            other => panic!("wrong error {other:?}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains("<memory>")
                && msg.contains("enc.w")
                && msg.contains("[2, 3]")
                && msg.contains("[3, 2]")
        );

        // The same through a file: the message names the file.
        let dir = TempDir::new("shape");
        let path = dir.join("m.safetensors");
        save(&path, &model(1.0), None, &Metadata::new()).unwrap();
        let mut dst = ParamStore::new();
        dst.insert("enc.w", Tensor::zeros(&[6]).unwrap()).unwrap();
        let err = load(&path, &mut dst, None).unwrap_err().to_string();
        assert!(err.contains(&path.display().to_string()), "{err}");
    }

    #[test]
    fn missing_and_extra_parameters_are_named() {
        // The model has a parameter the file lacks.
        let mut bigger = blank();
        bigger.insert("head.w", Tensor::full(&[4], 1.0).unwrap()).unwrap();
        match load_fails(&model(1.0), bigger) {
            CheckpointError::MissingParam { name, .. } => assert_eq!(name, "head.w"),
            other => panic!("wrong error {other:?}"),
        }
        // The file has a tensor the model lacks.
        let mut smaller = ParamStore::new();
        smaller.insert("enc.w", Tensor::full(&[2, 3], 1.0).unwrap()).unwrap();
        smaller.insert("temperature", Tensor::scalar(1.0)).unwrap();
        match load_fails(&model(1.0), smaller) {
            CheckpointError::UnexpectedTensor { name, .. } => assert_eq!(name, "enc.b"),
            other => panic!("wrong error {other:?}"),
        }
    }

    #[test]
    fn wrong_dtype_and_partial_adam_state_are_refused() {
        let st_bytes = to_bytes(&model(1.0), None, &Metadata::new()).unwrap();
        let st = SafeTensors::deserialize(&st_bytes).unwrap();
        let halves = [0u8; 12];
        let f16 = safetensors::tensor::TensorView::new(Dtype::F16, vec![2, 3], &halves).unwrap();
        let bytes = safetensors::serialize(
            [
                ("enc.w", f16),
                ("enc.b", st.tensor("enc.b").unwrap()),
                ("temperature", st.tensor("temperature").unwrap()),
            ],
            None,
        )
        .unwrap();
        let mut dst = blank();
        match from_bytes(&bytes, &mut dst, None).unwrap_err() {
            CheckpointError::Dtype { name, dtype, .. } => {
                assert_eq!((name.as_str(), dtype.as_str()), ("enc.w", "F16"))
            }
            other => panic!("wrong error {other:?}"),
        }
        assert_eq!(bits(&dst), bits(&blank()));

        // Adam moments of only one parameter.
        let m = st.tensor("enc.b").unwrap();
        let bytes = safetensors::serialize(
            [
                ("enc.w", st.tensor("enc.w").unwrap()),
                ("enc.b", m.clone()),
                ("temperature", st.tensor("temperature").unwrap()),
                ("__adam.m.enc.b", m.clone()),
                ("__adam.v.enc.b", m),
            ],
            Some(HashMap::from([(ADAM_STEP_KEY.to_string(), "5".to_string())])),
        )
        .unwrap();
        let err = from_bytes(&bytes, &mut dst, None).unwrap_err();
        assert!(matches!(err, CheckpointError::AdamState { .. }), "{err}");
        assert_eq!(bits(&dst), bits(&blank()));
    }

    #[test]
    fn truncated_and_foreign_files_are_corrupt_and_change_nothing() {
        let dir = TempDir::new("corrupt");
        let path = dir.join("c.safetensors");
        let mut src = model(1.0);
        let adam = trained_adam(&mut src);
        let full = to_bytes(&src, Some(&adam), &meta()).unwrap();
        let cases: Vec<(&str, Vec<u8>)> = vec![
            ("half", full[..full.len() / 2].to_vec()),
            ("one byte short", full[..full.len() - 1].to_vec()),
            ("header only", full[..8].to_vec()),
            ("empty", Vec::new()),
            ("text", b"this is not a safetensors file, just some text".to_vec()),
            ("json", b"{\"enc.w\": [1, 2, 3]}".to_vec()),
        ];
        for (what, bytes) in cases {
            fs::write(&path, &bytes).unwrap();
            let mut dst = blank();
            let mut adam2 = Adam::new(AdamConfig::default(), &dst);
            let err = load(&path, &mut dst, Some(&mut adam2)).unwrap_err();
            assert!(matches!(err, CheckpointError::Corrupt { .. }), "{what}: {err:?}");
            assert!(err.to_string().contains(&path.display().to_string()), "{what}: {err}");
            assert_eq!(bits(&dst), bits(&blank()), "{what}");
            assert_eq!(adam2.steps(), 0, "{what}");
            assert!(matches!(read_info(&path), Err(CheckpointError::Corrupt { .. })), "{what}");
        }
        let missing = dir.join("nope.safetensors");
        let err = load(&missing, &mut blank(), None).unwrap_err();
        assert!(matches!(&err, CheckpointError::Io { action: "read", .. }), "{err:?}");
    }

    #[test]
    fn reserved_names_and_misfit_optimisers_are_refused_on_save() {
        let mut bad_meta = meta();
        bad_meta.insert("__adam.step".into(), "1".into());
        assert!(matches!(to_bytes(&model(1.0), None, &bad_meta), Err(CheckpointError::Reserved { .. })));
        let mut bad_names = model(1.0);
        bad_names.insert("__adam.m.enc.w", Tensor::scalar(0.0)).unwrap();
        assert!(matches!(to_bytes(&bad_names, None, &meta()), Err(CheckpointError::Reserved { .. })));
        let other = Adam::new(AdamConfig::default(), &bad_names); // four parameters
        assert!(matches!(
            to_bytes(&model(1.0), Some(&other), &meta()),
            Err(CheckpointError::AdamMismatch(_))
        ));
        // Nor does loading into an optimiser built for another store modify anything.
        let mut src = model(1.0);
        let adam = trained_adam(&mut src);
        let bytes = to_bytes(&src, Some(&adam), &meta()).unwrap();
        let mut dst = blank();
        let mut wrong = Adam::new(AdamConfig::default(), &bad_names);
        assert!(matches!(
            from_bytes(&bytes, &mut dst, Some(&mut wrong)),
            Err(CheckpointError::AdamMismatch(_))
        ));
        assert_eq!(bits(&dst), bits(&blank()));
    }

    #[test]
    fn a_failed_save_leaves_the_old_file_intact_and_no_temporary_file() {
        let dir = TempDir::new("atomic");
        let path = dir.join("ckpt.safetensors");
        save(&path, &model(1.0), None, &meta()).unwrap();
        let old = fs::read(&path).unwrap();

        // A write that fails half-way (disk full, killed writer): the target is untouched.
        let new = to_bytes(&model(2.0), None, &meta()).unwrap();
        let err = write_atomic(&path, |w| {
            w.write_all(&new[..new.len() / 2])?;
            Err(io::Error::other("disk full"))
        })
        .unwrap_err();
        assert!(matches!(err, CheckpointError::Io { action: "write temporary file", .. }), "{err:?}");
        assert_eq!(fs::read(&path).unwrap(), old);
        assert_eq!(dir.entries(), vec!["ckpt.safetensors"]);

        // A directory that does not exist.
        let err = save(&dir.join("no/such/dir/c.safetensors"), &model(2.0), None, &meta()).unwrap_err();
        assert!(matches!(err, CheckpointError::Io { action: "create temporary file", .. }), "{err:?}");

        // The temporary path is taken by a directory: creating it fails.
        fs::create_dir(dir.join("ckpt.safetensors.tmp")).unwrap();
        assert!(save(&path, &model(2.0), None, &meta()).is_err());
        fs::remove_dir(dir.join("ckpt.safetensors.tmp")).unwrap();
        assert_eq!(fs::read(&path).unwrap(), old);

        // The rename fails (the target is a non-empty directory): the temp file is removed.
        let target = dir.join("taken");
        fs::create_dir(&target).unwrap();
        fs::write(target.join("keep"), b"x").unwrap();
        let err = save(&target, &model(2.0), None, &meta()).unwrap_err();
        assert!(
            matches!(err, CheckpointError::Io { action: "replace the file with its temporary file", .. }),
            "{err:?}"
        );
        assert_eq!(dir.entries(), vec!["ckpt.safetensors", "taken"]);

        // A successful save replaces the file whole.
        save(&path, &model(2.0), None, &meta()).unwrap();
        assert_eq!(fs::read(&path).unwrap(), new);
        assert_eq!(dir.entries(), vec!["ckpt.safetensors", "taken"]);
    }
}
