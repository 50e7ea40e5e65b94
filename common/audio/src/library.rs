//! A [`SoundLibrary`]: the set of source sounds an experiment draws from, either the
//! procedural sounds of [`crate::sounds`] or real recordings from a folder of WAV files.
//!
//! Folder layout rule: if the folder has any of the subfolders `train/`, `val/`, `test/`,
//! the `.wav` files directly inside each give that split (a missing subfolder is an empty
//! split, and loose `.wav` files beside the subfolders are an error because their split
//! would be a guess). Otherwise every `.wav` file directly in the folder is a training
//! sound. Files are ordered by file name within a split, and ids run through train, then
//! val, then test, as in the procedural library. Files not ending in `.wav` (any case)
//! and deeper subfolders are ignored. Every file is decoded when the library is built, so
//! a bad file is reported up front, by name.

use std::fs;
use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::error::AudioError;
use crate::resample::resample;
use crate::sounds::{self, Family, SoundSplit, NUM_SOUNDS};
use crate::wav::read_wav;

/// The sounds available to an experiment, each with a name and a split.
#[derive(Debug, Clone)]
pub struct SoundLibrary {
    folder: Option<Folder>,
}

#[derive(Debug, Clone)]
struct Folder {
    /// Sorted by split, then file name.
    entries: Vec<Recording>,
}

#[derive(Debug, Clone)]
struct Recording {
    name: String,
    path: PathBuf,
    split: SoundSplit,
    sample_rate: u32,
    mono: Vec<f32>,
}

impl Default for SoundLibrary {
    fn default() -> Self {
        Self::procedural()
    }
}

impl SoundLibrary {
    /// The [`NUM_SOUNDS`] procedural sounds with their fixed splits.
    pub fn procedural() -> Self {
        SoundLibrary { folder: None }
    }

    /// Loads every WAV file of `dir` following the layout rule in the module docs.
    ///
    /// # Errors
    /// [`AudioError::Io`] if `dir` cannot be listed, [`AudioError::NoSounds`] if it holds no
    /// `.wav` file, [`AudioError::AmbiguousSplit`] for loose files beside split subfolders,
    /// and any error of [`read_wav`] for the first bad file.
    pub fn from_folder(dir: impl AsRef<Path>) -> Result<Self, AudioError> {
        let dir = dir.as_ref();
        let split_dirs: Vec<(SoundSplit, PathBuf)> =
            SoundSplit::ALL.iter().map(|s| (*s, dir.join(s.as_str()))).filter(|(_, p)| p.is_dir()).collect();
        let loose = wav_files(dir)?;
        let mut listed: Vec<(SoundSplit, PathBuf)> = Vec::new();
        if split_dirs.is_empty() {
            listed.extend(loose.into_iter().map(|p| (SoundSplit::Train, p)));
        } else {
            if let Some(p) = loose.into_iter().next() {
                return Err(AudioError::AmbiguousSplit { path: p });
            }
            for (split, sub) in split_dirs {
                listed.extend(wav_files(&sub)?.into_iter().map(|p| (split, p)));
            }
        }
        if listed.is_empty() {
            return Err(AudioError::NoSounds { path: dir.into() });
        }
        let entries = listed
            .into_iter()
            .map(|(split, path)| {
                let data = read_wav(&path)?;
                let name = path.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
                Ok(Recording { name, split, sample_rate: data.sample_rate, mono: data.to_mono(), path })
            })
            .collect::<Result<_, AudioError>>()?;
        Ok(SoundLibrary { folder: Some(Folder { entries }) })
    }

    /// Whether this is the procedural library.
    pub fn is_procedural(&self) -> bool {
        self.folder.is_none()
    }

    /// Number of sounds; ids are `0..len()`.
    pub fn len(&self) -> usize {
        self.folder.as_ref().map_or(NUM_SOUNDS, |f| f.entries.len())
    }

    /// Always false: a folder library needs at least one file and the procedural one has
    /// [`NUM_SOUNDS`].
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn recording(&self, id: usize) -> Option<&Recording> {
        assert!(id < self.len(), "sound id {id} out of range 0..{}", self.len());
        self.folder.as_ref().map(|f| &f.entries[id])
    }

    /// Name of sound `id`: the procedural name, or the file name without `.wav`.
    ///
    /// # Panics
    /// If `id >= len()` (as do all methods here taking an id).
    pub fn name(&self, id: usize) -> String {
        self.recording(id).map_or_else(|| sounds::name(id), |r| r.name.clone())
    }

    /// Split of sound `id`.
    pub fn split(&self, id: usize) -> SoundSplit {
        self.recording(id).map_or_else(|| sounds::split(id), |r| r.split)
    }

    /// Family of a procedural sound; `None` for recordings.
    pub fn family(&self, id: usize) -> Option<Family> {
        match self.recording(id) {
            None => Some(sounds::family(id)),
            Some(_) => None,
        }
    }

    /// The file sound `id` was read from; `None` for procedural sounds.
    pub fn path(&self, id: usize) -> Option<&Path> {
        self.recording(id).map(|r| r.path.as_path())
    }

    /// The ids of `split`: contiguous, possibly empty for a folder library.
    pub fn ids(&self, split: SoundSplit) -> Range<usize> {
        match &self.folder {
            None => split.ids(),
            Some(f) => {
                let start = f.entries.iter().position(|r| r.split >= split).unwrap_or(f.entries.len());
                let len = f.entries[start..].iter().take_while(|r| r.split == split).count();
                start..start + len
            }
        }
    }

    /// Mono samples of sound `id` at `sample_rate` Hz: generated, or resampled from the
    /// recording (whose length is whatever the file holds).
    ///
    /// # Panics
    /// If `id >= len()` or `sample_rate == 0`.
    pub fn samples(&self, id: usize, sample_rate: u32) -> Vec<f32> {
        match self.recording(id) {
            None => sounds::generate(id, sample_rate),
            Some(r) => resample(&r.mono, r.sample_rate, sample_rate),
        }
    }
}

/// The `.wav` files directly in `dir`, sorted by file name.
fn wav_files(dir: &Path) -> Result<Vec<PathBuf>, AudioError> {
    let io_err = |source| AudioError::Io { path: dir.into(), source };
    let mut files = Vec::new();
    for entry in fs::read_dir(dir).map_err(io_err)? {
        let path = entry.map_err(io_err)?.path();
        let is_wav = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("wav"));
        if is_wav && !path.is_dir() {
            files.push(path);
        }
    }
    files.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wav::write_wav;
    use tempfile::TempDir;

    fn tone(n: usize) -> Vec<f32> {
        (0..n).map(|i| (i as f32 * 0.1).sin() * 0.5).collect()
    }

    #[test]
    fn procedural_library_mirrors_the_sounds_module() {
        let lib = SoundLibrary::procedural();
        assert!(lib.is_procedural() && !lib.is_empty());
        assert_eq!(lib.len(), NUM_SOUNDS);
        assert_eq!(lib.ids(SoundSplit::Val), 73..84);
        assert_eq!(lib.name(84), sounds::name(84));
        assert_eq!(lib.split(84), SoundSplit::Test);
        assert_eq!(lib.family(5), Some(Family::Engine));
        assert_eq!(lib.path(5), None);
        assert_eq!(lib.samples(7, 8_000), sounds::generate(7, 8_000));
    }

    #[test]
    fn flat_folder_is_all_train_sorted_by_file_name_and_resampled() {
        let dir = TempDir::new().unwrap();
        let a = tone(2_205);
        write_wav(dir.path().join("b_stereo.wav"), &[&a, &a], 22_050).unwrap();
        write_wav(dir.path().join("a_mono.WAV"), &[&tone(800)], 8_000).unwrap();
        std::fs::write(dir.path().join("README.txt"), "not a sound").unwrap();
        let lib = SoundLibrary::from_folder(dir.path()).unwrap();
        assert!(!lib.is_procedural());
        assert_eq!(lib.len(), 2);
        assert_eq!((lib.name(0), lib.name(1)), ("a_mono".to_string(), "b_stereo".to_string()));
        assert_eq!(lib.ids(SoundSplit::Train), 0..2);
        assert!(lib.ids(SoundSplit::Test).is_empty());
        assert_eq!(lib.family(0), None);
        assert_eq!(lib.path(1), Some(dir.path().join("b_stereo.wav").as_path()));
        assert_eq!(lib.samples(0, 16_000).len(), 1_600);
        assert_eq!(lib.samples(1, 16_000).len(), 1_600);
        assert_eq!(lib.samples(1, 22_050), a);
    }

    #[test]
    fn split_subfolders_give_the_splits_in_train_val_test_order() {
        let dir = TempDir::new().unwrap();
        for (sub, names) in [("test", &["z", "c"][..]), ("train", &["y", "x"][..])] {
            std::fs::create_dir(dir.path().join(sub)).unwrap();
            for n in names {
                write_wav(dir.path().join(sub).join(format!("{n}.wav")), &[&tone(100)], 16_000).unwrap();
            }
        }
        let lib = SoundLibrary::from_folder(dir.path()).unwrap();
        let names: Vec<String> = (0..lib.len()).map(|i| lib.name(i)).collect();
        assert_eq!(names, ["x", "y", "c", "z"]);
        assert_eq!(lib.ids(SoundSplit::Train), 0..2);
        assert!(lib.ids(SoundSplit::Val).is_empty());
        assert_eq!(lib.ids(SoundSplit::Test), 2..4);
        assert_eq!(lib.split(3), SoundSplit::Test);
    }

    #[test]
    fn loose_files_beside_split_subfolders_are_ambiguous() {
        let dir = TempDir::new().unwrap();
        std::fs::create_dir(dir.path().join("val")).unwrap();
        write_wav(dir.path().join("val/ok.wav"), &[&tone(100)], 16_000).unwrap();
        write_wav(dir.path().join("loose.wav"), &[&tone(100)], 16_000).unwrap();
        let err = SoundLibrary::from_folder(dir.path()).unwrap_err();
        assert!(
            matches!(&err, AudioError::AmbiguousSplit { path } if path.ends_with("loose.wav")),
            "{err:?}"
        );
    }

    #[test]
    fn a_bad_file_is_reported_by_name() {
        let dir = TempDir::new().unwrap();
        write_wav(dir.path().join("good.wav"), &[&tone(100)], 16_000).unwrap();
        std::fs::write(dir.path().join("bad.wav"), "hello").unwrap();
        let err = SoundLibrary::from_folder(dir.path()).unwrap_err();
        assert!(matches!(err, AudioError::NotWav { .. }), "{err:?}");
        assert!(err.to_string().contains("bad.wav"), "{err}");
    }

    #[test]
    fn empty_or_missing_folders_are_errors() {
        let dir = TempDir::new().unwrap();
        let err = SoundLibrary::from_folder(dir.path()).unwrap_err();
        assert!(matches!(err, AudioError::NoSounds { .. }), "{err:?}");
        let missing = dir.path().join("missing");
        let err = SoundLibrary::from_folder(&missing).unwrap_err();
        assert!(matches!(&err, AudioError::Io { path, .. } if *path == missing), "{err:?}");
    }
}
