//! Errors of the acoustics layer.

use std::path::PathBuf;

/// What can be wrong with an acoustics request.
#[derive(Debug, thiserror::Error)]
pub enum AcousticsError {
    /// An absorption coefficient outside (0, 1).
    #[error("absorption {0} must be strictly between 0 and 1")]
    Absorption(f32),
    /// A room size that is not positive.
    #[error("room size {0:?} must be positive in every dimension (metres)")]
    RoomSize([f32; 3]),
    /// A position outside the room.
    #[error("{what} {pos:?} is outside the {size:?} m room")]
    OutsideRoom {
        /// "source" or "receiver".
        what: &'static str,
        /// The position given.
        pos: [f32; 3],
        /// The room.
        size: [f32; 3],
    },
    /// A sample rate that cannot hold the spectrogram pipeline.
    #[error("sample rate {0} Hz is out of range (1000..=192000)")]
    SampleRate(u32),
    /// An RIR length that is not positive or too long.
    #[error("RIR length {0} s is out of range (0, 10]")]
    Seconds(f32),
    /// A signal too short for one STFT frame, or empty.
    #[error("{0}: signal is empty")]
    Empty(String),
    /// A file that could not be written.
    #[error("cannot write {path}: {cause}")]
    Write {
        /// File.
        path: PathBuf,
        /// Cause.
        cause: std::io::Error,
    },
    /// A file that could not be read.
    #[error("cannot read {path}: {cause}")]
    Read {
        /// File.
        path: PathBuf,
        /// Cause.
        cause: std::io::Error,
    },
    /// A file that is not a little-endian float32 `.npy` array in C order.
    #[error("{path}: {what}")]
    Npy {
        /// File.
        path: PathBuf,
        /// What is wrong with it.
        what: String,
    },
}
