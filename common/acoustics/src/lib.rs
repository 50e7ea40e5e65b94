//! Acoustics of MASTAVN scenes: binaural room impulse responses between
//! grid nodes, FFT convolution of the source sound, and SoundSpaces'
//! spectrogram observation.
//!
//! Layers, bottom up: [`bands`], [`head`], [`room`] → [`geometry`],
//! [`paths`] → [`scene`] → [`rir`] → [`convolve`], [`spectrogram`] →
//! [`hearing`] (the per-step observation with its caches).

pub mod bands;
pub mod bench;
pub mod cache;
pub mod convolve;
pub mod cue;
pub mod decay;
pub mod error;
pub mod geometry;
pub mod head;
pub mod hearing;
pub mod npy;
pub mod paths;
pub mod rir;
pub mod room;
pub mod scene;
pub mod spectrogram;
pub mod survey;
pub mod synth;

use serde::{Deserialize, Serialize};

pub use error::AcousticsError;

/// Speed of sound, m/s.
pub const SPEED_OF_SOUND: f32 = 343.0;

/// How impulse responses are synthesised.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RirConfig {
    /// Samples per second.
    pub sample_rate: u32,
    /// Length of each response, seconds (later sound is cut).
    pub seconds: f32,
    /// Highest image-source order (walls, floor and ceiling).
    pub max_order: u32,
    /// Source height above the floor, metres.
    pub source_height: f32,
    /// Listener ear height above the floor, metres.
    pub ear_height: f32,
    /// Include sound transmitted through walls.
    pub transmission: bool,
    /// Include the late reverberation tail.
    pub tail: bool,
}

impl RirConfig {
    /// Defaults for a sample rate: 0.5 s responses, image order 2, source
    /// and ears at 1.5 m, transmission and tail on.
    pub fn for_rate(sample_rate: u32) -> RirConfig {
        RirConfig {
            sample_rate,
            seconds: 0.5,
            max_order: 2,
            source_height: 1.5,
            ear_height: 1.5,
            transmission: true,
            tail: true,
        }
    }

    /// Checks the sample rate and length.
    pub fn validate(&self) -> Result<(), AcousticsError> {
        if !(1000..=192_000).contains(&self.sample_rate) {
            return Err(AcousticsError::SampleRate(self.sample_rate));
        }
        if !(self.seconds > 0.0 && self.seconds <= 10.0) {
            return Err(AcousticsError::Seconds(self.seconds));
        }
        Ok(())
    }

    /// Samples per channel.
    pub fn len(&self) -> usize {
        (self.seconds * self.sample_rate as f32).round().max(1.0) as usize
    }

    /// Never true; for clippy.
    pub fn is_empty(&self) -> bool {
        false
    }
}
