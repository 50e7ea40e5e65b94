//! Audio signals for MASTAVN: the procedural sound library, WAV files and
//! resampling. (Being written.)
