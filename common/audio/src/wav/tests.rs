use std::f64::consts::PI;
use std::fs;

use hound::{SampleFormat, WavSpec, WavWriter};
use tempfile::TempDir;

use super::*;

fn spec(channels: u16, rate: u32, bits: u16, format: SampleFormat) -> WavSpec {
    WavSpec { channels, sample_rate: rate, bits_per_sample: bits, sample_format: format }
}

/// Hand-built RIFF/WAVE bytes with a 16-byte fmt chunk, for encodings hound cannot write.
fn raw_wav(format_tag: u16, channels: u16, rate: u32, bits: u16, data: &[u8]) -> Vec<u8> {
    let block_align = channels * bits / 8;
    let mut b = Vec::new();
    b.extend_from_slice(b"RIFF");
    b.extend_from_slice(&(4 + 24 + 8 + data.len() as u32).to_le_bytes());
    b.extend_from_slice(b"WAVEfmt ");
    b.extend_from_slice(&16u32.to_le_bytes());
    b.extend_from_slice(&format_tag.to_le_bytes());
    b.extend_from_slice(&channels.to_le_bytes());
    b.extend_from_slice(&rate.to_le_bytes());
    b.extend_from_slice(&(rate * block_align as u32).to_le_bytes());
    b.extend_from_slice(&block_align.to_le_bytes());
    b.extend_from_slice(&bits.to_le_bytes());
    b.extend_from_slice(b"data");
    b.extend_from_slice(&(data.len() as u32).to_le_bytes());
    b.extend_from_slice(data);
    b
}

fn assert_names_file(err: &AudioError, path: &Path) {
    let msg = err.to_string();
    assert!(msg.contains(&path.display().to_string()), "message {msg:?} does not name {}", path.display());
}

#[test]
fn mono_float_round_trip_is_exact() {
    let dir = TempDir::new().unwrap();
    let path = dir.path().join("mono.wav");
    let x: Vec<f32> = (0..1000).map(|i| ((i as f32) * 0.37).sin() * 0.8).collect();
    write_wav_mono(&path, &x, 22_050).unwrap();
    let data = read_wav(&path).unwrap();
    assert_eq!(data.sample_rate, 22_050);
    assert_eq!(data.channels, vec![x.clone()]);
    assert_eq!(read_wav_mono(&path, 22_050).unwrap(), x);
}

#[test]
fn stereo_keeps_channels_or_averages_them() {
    let dir = TempDir::new().unwrap();
    let path = dir.path().join("stereo.wav");
    let left = vec![0.5f32, -0.25, 1.0, 0.0];
    let right = vec![-0.5f32, 0.75, 0.0, 0.5];
    write_wav(&path, &[&left, &right], 8_000).unwrap();
    assert_eq!(read_wav_channels(&path, 8_000).unwrap(), vec![left, right]);
    assert_eq!(read_wav_mono(&path, 8_000).unwrap(), vec![0.0, 0.25, 0.5, 0.25]);
}

#[test]
fn integer_pcm_of_every_width_is_scaled_to_unit_range() {
    let dir = TempDir::new().unwrap();
    for bits in [8u16, 16, 24, 32] {
        let path = dir.path().join(format!("int{bits}.wav"));
        let full = 1i64 << (bits - 1);
        let mut w = WavWriter::create(&path, spec(1, 16_000, bits, SampleFormat::Int)).unwrap();
        for v in [full / 2, -full, full - 1, 0] {
            w.write_sample(v as i32).unwrap();
        }
        w.finalize().unwrap();
        let got = read_wav_mono(&path, 16_000).unwrap();
        let step = 1.0 / full as f32;
        assert_eq!(got.len(), 4);
        assert!((got[0] - 0.5).abs() < 1e-6, "{bits}-bit: {got:?}");
        assert_eq!(got[1], -1.0, "{bits}-bit: {got:?}");
        assert!((got[2] - (1.0 - step)).abs() < 1e-6, "{bits}-bit: {got:?}");
        assert_eq!(got[3], 0.0);
    }
}

#[test]
fn reading_resamples_to_the_requested_rate() {
    let dir = TempDir::new().unwrap();
    let path = dir.path().join("tone.wav");
    let x: Vec<f32> = (0..44_100).map(|i| (2.0 * PI * 1000.0 * i as f64 / 44_100.0).sin() as f32).collect();
    write_wav(&path, &[&x, &x], 44_100).unwrap();
    let mono = read_wav_mono(&path, 16_000).unwrap();
    let chans = read_wav_channels(&path, 16_000).unwrap();
    assert_eq!(mono.len(), 16_000);
    assert_eq!(chans.len(), 2);
    assert_eq!(chans[0], mono);
    let peak = mono[4_000..12_000].iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!((peak - 1.0).abs() < 0.01, "peak {peak}");
}

#[test]
fn missing_file_is_an_io_error_naming_it() {
    let dir = TempDir::new().unwrap();
    let path = dir.path().join("nope.wav");
    let err = read_wav(&path).unwrap_err();
    assert!(matches!(&err, AudioError::Io { path: p, .. } if *p == path), "{err:?}");
    assert_names_file(&err, &path);
}

#[test]
fn folder_is_unreadable_as_a_wav() {
    let dir = TempDir::new().unwrap();
    let err = read_wav(dir.path()).unwrap_err();
    assert!(matches!(err, AudioError::Io { .. } | AudioError::NotWav { .. }), "{err:?}");
    assert_names_file(&err, dir.path());
}

#[test]
fn text_file_is_not_a_wav() {
    let dir = TempDir::new().unwrap();
    for (name, bytes) in [("notes.wav", &b"these are my notes, not audio\n"[..]), ("tiny.wav", b"RI")] {
        let path = dir.path().join(name);
        fs::write(&path, bytes).unwrap();
        let err = read_wav_mono(&path, 16_000).unwrap_err();
        assert!(matches!(&err, AudioError::NotWav { path: p, .. } if *p == path), "{err:?}");
        assert_names_file(&err, &path);
    }
}

#[test]
fn wav_with_zero_samples_is_empty() {
    let dir = TempDir::new().unwrap();
    let path = dir.path().join("empty.wav");
    WavWriter::create(&path, spec(1, 16_000, 16, SampleFormat::Int)).unwrap().finalize().unwrap();
    let err = read_wav(&path).unwrap_err();
    assert!(matches!(&err, AudioError::Empty { path: p } if *p == path), "{err:?}");
    assert_names_file(&err, &path);
}

#[test]
fn three_channels_are_rejected() {
    let dir = TempDir::new().unwrap();
    let path = dir.path().join("surround.wav");
    let mut w = WavWriter::create(&path, spec(3, 16_000, 16, SampleFormat::Int)).unwrap();
    for v in [1i16, 2, 3, 4, 5, 6] {
        w.write_sample(v).unwrap();
    }
    w.finalize().unwrap();
    let err = read_wav_mono(&path, 16_000).unwrap_err();
    assert!(matches!(&err, AudioError::TooManyChannels { channels: 3, .. }), "{err:?}");
    assert_names_file(&err, &path);
}

#[test]
fn compressed_and_64_bit_float_encodings_are_unsupported() {
    let dir = TempDir::new().unwrap();
    let cases = [
        ("adpcm.wav", raw_wav(2, 1, 8_000, 8, &[0; 16])),
        ("double.wav", raw_wav(3, 1, 8_000, 64, &[0; 16])),
    ];
    for (name, bytes) in cases {
        let path = dir.path().join(name);
        fs::write(&path, bytes).unwrap();
        let err = read_wav(&path).unwrap_err();
        assert!(matches!(&err, AudioError::UnsupportedFormat { .. }), "{name}: {err:?}");
        assert_names_file(&err, &path);
    }
    // The same hand-built header with PCM 16-bit reads fine, so the failures above are
    // about the encoding and not about the header builder.
    let path = dir.path().join("pcm.wav");
    fs::write(&path, raw_wav(1, 1, 8_000, 16, &[0, 64, 0, 192])).unwrap();
    assert_eq!(read_wav(&path).unwrap().channels, vec![vec![0.5, -0.5]]);
}

#[test]
fn zero_target_rate_is_an_error() {
    let dir = TempDir::new().unwrap();
    let path = dir.path().join("x.wav");
    write_wav_mono(&path, &[0.1, 0.2], 8_000).unwrap();
    let err = read_wav_mono(&path, 0).unwrap_err();
    assert!(matches!(err, AudioError::ZeroSampleRate { .. }), "{err:?}");
}

#[test]
fn bad_write_requests_are_errors_naming_the_file() {
    let dir = TempDir::new().unwrap();
    let path = dir.path().join("out.wav");
    let none: [&[f32]; 0] = [];
    let bad = [
        write_wav(&path, &none, 16_000),
        write_wav(&path, &[&[0.0f32, 1.0][..], &[0.0][..]], 16_000),
        write_wav_mono(&path, &[f32::NAN], 16_000),
        write_wav_mono(&path, &[0.0], 0),
        write_wav_mono(dir.path().join("no/such/dir/out.wav"), &[0.0], 16_000),
    ];
    for r in bad {
        let err = r.unwrap_err();
        assert!(matches!(err, AudioError::Write { .. }), "{err:?}");
        assert!(err.to_string().contains("out.wav"), "{err}");
    }
}
