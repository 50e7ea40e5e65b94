//! WAV file input and output.
//!
//! Terms: a *frame* is one sample per channel at one instant; a file's *sample rate* is
//! frames per second. Audio here is *planar*: one `Vec<f32>` per channel, values nominally
//! in [-1, 1]. Integer PCM of `b` bits is scaled by `1 / 2^(b−1)`, so full-scale negative is
//! exactly −1. Files are read as PCM 8/16/24/32-bit integer or 32-bit IEEE float, mono or
//! stereo, at any sample rate, and written as 32-bit float.

use std::fs::File;
use std::io::{self, BufReader};
use std::path::{Path, PathBuf};

use hound::{SampleFormat, WavReader, WavSpec, WavWriter};

use crate::error::AudioError;
use crate::resample::resample;

/// Decoded contents of a WAV file at its own sample rate.
#[derive(Debug, Clone, PartialEq)]
pub struct WavData {
    /// Frames per second, as stored in the file.
    pub sample_rate: u32,
    /// One vector per channel (one or two), all of the same length.
    pub channels: Vec<Vec<f32>>,
}

impl WavData {
    /// Number of frames (samples per channel).
    pub fn frames(&self) -> usize {
        self.channels.first().map_or(0, Vec::len)
    }

    /// The channels averaged into one (stereo becomes `(left + right) / 2`).
    pub fn to_mono(&self) -> Vec<f32> {
        match self.channels.as_slice() {
            [mono] => mono.clone(),
            chans => {
                let k = chans.len() as f32;
                (0..self.frames()).map(|i| chans.iter().map(|c| c[i]).sum::<f32>() / k).collect()
            }
        }
    }
}

/// Reads a WAV file at its own sample rate, keeping its channels.
///
/// # Errors
/// [`AudioError::Io`] if the file is missing or unreadable, [`AudioError::NotWav`] if it is
/// not a well-formed WAV file, [`AudioError::UnsupportedFormat`] for encodings other than
/// PCM integer (8/16/24/32-bit) or 32-bit float, [`AudioError::TooManyChannels`] beyond
/// stereo and [`AudioError::Empty`] when it holds no samples.
pub fn read_wav(path: impl AsRef<Path>) -> Result<WavData, AudioError> {
    let path = path.as_ref();
    let file = File::open(path).map_err(|source| AudioError::Io { path: path.into(), source })?;
    let mut reader = WavReader::new(BufReader::new(file)).map_err(|e| open_error(path, e))?;
    let spec = reader.spec();
    if spec.channels > 2 {
        return Err(AudioError::TooManyChannels { path: path.into(), channels: spec.channels });
    }
    if spec.sample_rate == 0 {
        return Err(not_wav(path, "sample rate in header is 0 Hz"));
    }
    let interleaved: Vec<f32> = match (spec.sample_format, spec.bits_per_sample) {
        (SampleFormat::Float, 32) => collect(path, reader.samples::<f32>())?,
        (SampleFormat::Int, bits @ (8 | 16 | 24 | 32)) => {
            let scale = 1.0 / (1u64 << (bits - 1)) as f64;
            collect(path, reader.samples::<i32>().map(|s| s.map(|v| (v as f64 * scale) as f32)))?
        }
        (format, bits) => {
            return Err(AudioError::UnsupportedFormat {
                path: path.into(),
                detail: format!("{bits}-bit {format:?} samples"),
            })
        }
    };
    if interleaved.is_empty() {
        return Err(AudioError::Empty { path: path.into() });
    }
    if let Some(i) = interleaved.iter().position(|v| !v.is_finite()) {
        return Err(not_wav(path, &format!("sample {i} is not a finite number")));
    }
    let n_chan = spec.channels as usize;
    let channels =
        (0..n_chan).map(|c| interleaved.iter().skip(c).step_by(n_chan).copied().collect()).collect();
    Ok(WavData { sample_rate: spec.sample_rate, channels })
}

/// Reads a WAV file as one channel (stereo averaged) resampled to `sample_rate` Hz.
///
/// # Errors
/// Those of [`read_wav`], and [`AudioError::ZeroSampleRate`] if `sample_rate` is 0.
pub fn read_wav_mono(path: impl AsRef<Path>, sample_rate: u32) -> Result<Vec<f32>, AudioError> {
    let path = path.as_ref();
    check_rate(path, sample_rate)?;
    let data = read_wav(path)?;
    Ok(resample(&data.to_mono(), data.sample_rate, sample_rate))
}

/// Reads a WAV file keeping its channels, each resampled to `sample_rate` Hz.
///
/// # Errors
/// Those of [`read_wav`], and [`AudioError::ZeroSampleRate`] if `sample_rate` is 0.
pub fn read_wav_channels(path: impl AsRef<Path>, sample_rate: u32) -> Result<Vec<Vec<f32>>, AudioError> {
    let path = path.as_ref();
    check_rate(path, sample_rate)?;
    let data = read_wav(path)?;
    Ok(data.channels.iter().map(|c| resample(c, data.sample_rate, sample_rate)).collect())
}

/// Writes one channel as a 32-bit float WAV file.
///
/// # Errors
/// See [`write_wav`].
pub fn write_wav_mono(path: impl AsRef<Path>, samples: &[f32], sample_rate: u32) -> Result<(), AudioError> {
    write_wav(path, &[samples], sample_rate)
}

/// Writes planar channels (all of the same length, at least one) as a 32-bit float WAV
/// file, creating or replacing `path`.
///
/// # Errors
/// [`AudioError::Write`] if there are no channels, more than 65535, channels of unequal
/// length, non-finite samples, a zero sample rate, or the file cannot be written.
pub fn write_wav<C: AsRef<[f32]>>(
    path: impl AsRef<Path>,
    channels: &[C],
    sample_rate: u32,
) -> Result<(), AudioError> {
    let path = path.as_ref();
    let fail = |reason: String| AudioError::Write { path: path.into(), reason };
    let chans: Vec<&[f32]> = channels.iter().map(AsRef::as_ref).collect();
    let n_chan = u16::try_from(chans.len()).map_err(|_| fail(format!("{} channels", chans.len())))?;
    let Some(first) = chans.first() else { return Err(fail("no channels given".into())) };
    if let Some(c) = chans.iter().position(|c| c.len() != first.len()) {
        return Err(fail(format!(
            "channel {c} has {} samples, channel 0 has {}",
            chans[c].len(),
            first.len()
        )));
    }
    if sample_rate == 0 {
        return Err(fail("sample rate is 0 Hz".into()));
    }
    if let Some(c) = chans.iter().position(|c| c.iter().any(|v| !v.is_finite())) {
        return Err(fail(format!("channel {c} contains non-finite samples")));
    }
    let spec =
        WavSpec { channels: n_chan, sample_rate, bits_per_sample: 32, sample_format: SampleFormat::Float };
    let hound_fail = |e: hound::Error| fail(e.to_string());
    let mut writer = WavWriter::create(path, spec).map_err(hound_fail)?;
    for i in 0..first.len() {
        for c in &chans {
            writer.write_sample(c[i]).map_err(hound_fail)?;
        }
    }
    writer.finalize().map_err(hound_fail)
}

fn check_rate(path: &Path, sample_rate: u32) -> Result<(), AudioError> {
    if sample_rate == 0 {
        return Err(AudioError::ZeroSampleRate { path: path.into() });
    }
    Ok(())
}

fn collect(
    path: &Path,
    samples: impl Iterator<Item = Result<f32, hound::Error>>,
) -> Result<Vec<f32>, AudioError> {
    samples.collect::<Result<_, _>>().map_err(|e| not_wav(path, &format!("bad sample data: {e}")))
}

fn not_wav(path: &Path, reason: &str) -> AudioError {
    AudioError::NotWav { path: PathBuf::from(path), reason: reason.to_string() }
}

/// Sorts hound's header errors into ours. The file is already open, so running out of
/// bytes (`UnexpectedEof`, or hound's own `Other` "Failed to read enough bytes") means
/// "not a WAV file" rather than "cannot read".
fn open_error(path: &Path, e: hound::Error) -> AudioError {
    match e {
        hound::Error::IoError(source)
            if matches!(source.kind(), io::ErrorKind::UnexpectedEof | io::ErrorKind::Other) =>
        {
            not_wav(path, "file ends inside the WAV header")
        }
        hound::Error::IoError(source) => AudioError::Io { path: path.into(), source },
        // hound reports 64-bit float and odd bit depths as header format errors.
        hound::Error::FormatError(msg) if msg.starts_with("bits per sample") => {
            AudioError::UnsupportedFormat { path: path.into(), detail: msg.to_string() }
        }
        hound::Error::FormatError(msg) => not_wav(path, msg),
        hound::Error::Unsupported => AudioError::UnsupportedFormat {
            path: path.into(),
            detail: "compressed or unknown encoding (only PCM integer and IEEE float are read)".into(),
        },
        other => not_wav(path, &other.to_string()),
    }
}

#[cfg(test)]
mod tests;
