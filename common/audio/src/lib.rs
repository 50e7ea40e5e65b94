//! Audio signals for MASTAVN: the procedural sound library that agents navigate towards,
//! WAV file input and output, and band-limited resampling.
//!
//! Terms used across the crate: a *sound* is a mono signal a source emits, identified by a
//! *sound id*; the *sound split* (train / val / test) decides which sounds an experiment
//! may train on ("heard") and which are held out ("unheard"). Signals are `f32` samples
//! nominally in [-1, 1] at a *sample rate* in Hz chosen by the caller.

#![warn(missing_docs)]

mod error;
mod fir;
pub mod library;
pub mod resample;
pub mod sounds;
pub mod wav;

pub use error::AudioError;
pub use library::SoundLibrary;
pub use resample::resample;
pub use sounds::{Family, SoundSplit, NUM_SOUNDS};
pub use wav::{read_wav, read_wav_channels, read_wav_mono, write_wav, write_wav_mono, WavData};
