//! The one error type of this crate. Every variant that concerns a file names it, so a
//! message such as "sounds/test/dog.wav has 6 channels" tells the user what to fix.

use std::io;
use std::path::PathBuf;

/// Everything that can go wrong reading, writing or collecting audio files.
#[derive(Debug, thiserror::Error)]
pub enum AudioError {
    /// The file or folder is missing or the operating system refused to read it.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file or folder that could not be read.
        path: PathBuf,
        /// What the operating system reported.
        #[source]
        source: io::Error,
    },
    /// The file exists but is not a well-formed WAV file (for example a text file).
    #[error("{} is not a readable WAV file: {reason}", path.display())]
    NotWav {
        /// The offending file.
        path: PathBuf,
        /// What the WAV parser found wrong.
        reason: String,
    },
    /// The WAV file is well formed but holds zero samples.
    #[error("{} holds no audio samples", path.display())]
    Empty {
        /// The offending file.
        path: PathBuf,
    },
    /// The WAV file has more channels than this crate handles (mono and stereo only).
    #[error("{} has {channels} channels; only mono and stereo WAV files are supported", path.display())]
    TooManyChannels {
        /// The offending file.
        path: PathBuf,
        /// The number of channels in its header.
        channels: u16,
    },
    /// The WAV file uses an encoding other than PCM 8/16/24/32-bit integer or 32-bit float.
    #[error("{} uses an unsupported sample format: {detail}", path.display())]
    UnsupportedFormat {
        /// The offending file.
        path: PathBuf,
        /// Which encoding was found.
        detail: String,
    },
    /// Writing a WAV file failed, or the data handed in cannot be written.
    #[error("cannot write {}: {reason}", path.display())]
    Write {
        /// The file being written.
        path: PathBuf,
        /// Why it failed.
        reason: String,
    },
    /// A requested sample rate is zero.
    #[error("cannot produce audio for {} at a sample rate of 0 Hz", path.display())]
    ZeroSampleRate {
        /// The file whose audio was requested.
        path: PathBuf,
    },
    /// A sound folder contains no `.wav` files.
    #[error("sound folder {} contains no .wav files", path.display())]
    NoSounds {
        /// The folder that was scanned.
        path: PathBuf,
    },
    /// A sound folder has `train/`, `val/` or `test/` subfolders and also loose `.wav`
    /// files beside them, so the split of those files is ambiguous.
    #[error(
        "{} lies beside train/ val/ test/ subfolders, so its split is ambiguous; \
         move it into one of them",
        path.display()
    )]
    AmbiguousSplit {
        /// The loose WAV file.
        path: PathBuf,
    },
}
