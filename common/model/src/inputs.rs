//! A whole rollout segment as the learner trains on it ([`SegmentInputs`]), and the owned
//! copy of some of its environments ([`SeqBuffers`]) that [`crate::Policy::evaluate`]
//! reads.
//!
//! One PPO update evaluates every environment of a segment once per epoch, each time
//! with new parameters. Whatever a policy derives from the observations alone (MAST: the
//! patch matrices of its embeddings) is the same every time, so [`SegmentInputs`] keeps
//! it per environment, computed once ([`crate::Policy::prepare`], or on first use) and then
//! shared by the epochs (and threads) without a copy. Fill the cache on the thread that
//! owns the `SegmentInputs` where that can be done: buffers that live for a whole update
//! but are made on short-lived minibatch threads push glibc's per-thread arenas past
//! their 64 MiB heaps, which glibc unmaps and maps again (page faults on every update).

use std::sync::{Arc, OnceLock};

use mastavn_nn::Tensor;

use crate::{ModelError, Result, SeqObs};

/// Observations, start states and dones of some environments over a segment, owned:
/// what [`crate::Policy::evaluate`] reads for one minibatch.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SeqBuffers {
    steps: usize,
    envs: usize,
    depth: Vec<f32>,
    audio: Vec<f32>,
    state: Vec<f32>,
    dones: Vec<u8>,
}

impl SeqBuffers {
    /// As the policy reads it.
    pub fn view(&self) -> SeqObs<'_> {
        SeqObs {
            steps: self.steps,
            envs: self.envs,
            depth: &self.depth,
            audio: &self.audio,
            state: &self.state,
            dones: &self.dones,
        }
    }
}

/// Every environment of a segment (the layouts of [`SeqObs`]: observations
/// `[step][env][agent]`, states `[env][agent]`, dones `[step][env]`), plus a
/// per-environment cache of parameter-free inputs that one policy fills
/// ([`SegmentInputs::cached`]). Use one per policy: the cache holds that policy's
/// layout.
#[derive(Debug)]
pub struct SegmentInputs<'s> {
    steps: usize,
    envs: usize,
    depth: &'s [f32],
    audio: &'s [f32],
    state: &'s [f32],
    dones: Vec<u8>,
    cache: Vec<OnceLock<Vec<Arc<Tensor>>>>,
}

impl<'s> SegmentInputs<'s> {
    /// `steps × envs` environment-steps of buffers in [`SeqObs`]'s layouts; each
    /// buffer's length must be a multiple of its rows (steps × envs, or envs for the
    /// state; empty if there are none), the dones one per row.
    pub fn new(
        steps: usize,
        envs: usize,
        depth: &'s [f32],
        audio: &'s [f32],
        state: &'s [f32],
        dones: Vec<u8>,
    ) -> Result<Self> {
        let rows = steps * envs;
        // A length that is not a multiple of its rows: the nearest one above is named
        // (an empty segment has empty buffers).
        let fits = |what: &'static str, len: usize, per: usize| match per {
            0 if len == 0 => Ok(()),
            0 => Err(ModelError::Size { what, expected: 0, got: len }),
            _ if len.is_multiple_of(per) => Ok(()),
            _ => Err(ModelError::Size { what, expected: len.div_ceil(per) * per, got: len }),
        };
        fits("depth", depth.len(), rows)?;
        fits("audio", audio.len(), rows)?;
        fits("state", state.len(), envs)?;
        if dones.len() != rows {
            return Err(ModelError::Size { what: "dones", expected: rows, got: dones.len() });
        }
        let cache = (0..envs).map(|_| OnceLock::new()).collect();
        Ok(SegmentInputs { steps, envs, depth, audio, state, dones, cache })
    }

    /// Steps.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Environments.
    pub fn envs(&self) -> usize {
        self.envs
    }

    /// All environments as one sequence.
    pub fn seq(&self) -> SeqObs<'_> {
        SeqObs {
            steps: self.steps,
            envs: self.envs,
            depth: self.depth,
            audio: self.audio,
            state: self.state,
            dones: &self.dones,
        }
    }

    /// An error naming the first of `envs` that is not an environment of the segment.
    pub fn check_envs(&self, envs: &[usize]) -> Result<()> {
        match envs.iter().find(|&&e| e >= self.envs) {
            Some(&e) => Err(ModelError::Config(format!(
                "environment {e} is not in a segment of {} environments",
                self.envs
            ))),
            None => Ok(()),
        }
    }

    /// The depth images of environment `env` at step `t`, its agents in order (panics
    /// unless `t < steps` and `env < envs`).
    pub fn depth_at(&self, t: usize, env: usize) -> &'s [f32] {
        let len = self.depth.len() / (self.steps * self.envs);
        &self.depth[(t * self.envs + env) * len..][..len]
    }

    /// The spectrograms of environment `env` at step `t`, its agents in order (panics
    /// unless `t < steps` and `env < envs`).
    pub fn audio_at(&self, t: usize, env: usize) -> &'s [f32] {
        let len = self.audio.len() / (self.steps * self.envs);
        &self.audio[(t * self.envs + env) * len..][..len]
    }

    /// The start states of environments `envs`, `[env][agent]` in that order.
    pub fn states_of(&self, envs: &[usize]) -> Vec<f32> {
        let len = self.state.len().checked_div(self.envs).unwrap_or(0);
        envs.iter().flat_map(|&e| &self.state[e * len..(e + 1) * len]).copied().collect()
    }

    /// The dones of environments `envs`, `[step][env]` in that order.
    pub fn dones_of(&self, envs: &[usize]) -> Vec<u8> {
        (0..self.steps).flat_map(|t| envs.iter().map(move |&e| self.dones[t * self.envs + e])).collect()
    }

    /// Environments `envs` (in that order; each below [`SegmentInputs::envs`]) copied
    /// out as one sequence.
    pub fn select(&self, envs: &[usize]) -> SeqBuffers {
        let mut out = SeqBuffers {
            steps: self.steps,
            envs: envs.len(),
            state: self.states_of(envs),
            dones: self.dones_of(envs),
            ..SeqBuffers::default()
        };
        for t in 0..self.steps {
            for &e in envs {
                out.depth.extend_from_slice(self.depth_at(t, e));
                out.audio.extend_from_slice(self.audio_at(t, e));
            }
        }
        out
    }

    /// Whether environment `env`'s cache is filled (false for an index out of range).
    pub fn is_cached(&self, env: usize) -> bool {
        self.cache.get(env).is_some_and(|slot| slot.get().is_some())
    }

    /// What a policy derives from environment `env`'s observations alone: `make`'s
    /// result, computed the first time it is asked for and shared afterwards. Threads
    /// asking for the same environment at once may both compute it (the first stored
    /// wins; `make` must give the same tensors every time).
    pub fn cached(
        &self,
        env: usize,
        make: impl FnOnce() -> Result<Vec<Arc<Tensor>>>,
    ) -> Result<&[Arc<Tensor>]> {
        self.check_envs(&[env])?;
        let slot = &self.cache[env];
        if let Some(v) = slot.get() {
            return Ok(v);
        }
        let made = make()?;
        Ok(slot.get_or_init(|| made))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 3 steps × 4 envs; every float names its (step, env) and position.
    fn inputs(depth: &mut Vec<f32>, audio: &mut Vec<f32>, state: &mut Vec<f32>) -> Vec<u8> {
        for t in 0..3 {
            for e in 0..4 {
                depth.extend((0..6).map(|i| (100 * t + 10 * e + i) as f32));
                audio.extend((0..4).map(|i| -((100 * t + 10 * e + i) as f32)));
            }
        }
        state.extend((0..4 * 2).map(|i| i as f32 * 0.5));
        (0..12).map(|i| u8::from(i % 5 == 0)).collect()
    }

    #[test]
    fn select_copies_the_environments_in_the_order_asked() {
        let (mut d, mut a, mut s) = (Vec::new(), Vec::new(), Vec::new());
        let dones = inputs(&mut d, &mut a, &mut s);
        let si = SegmentInputs::new(3, 4, &d, &a, &s, dones.clone()).unwrap();
        let got = si.select(&[3, 1]);
        let v = got.view();
        assert_eq!((v.steps, v.envs), (3, 2));
        let mut want_depth = Vec::new();
        for t in 0..3 {
            for e in [3, 1] {
                want_depth.extend((0..6).map(|i| (100 * t + 10 * e + i) as f32));
            }
        }
        assert_eq!(v.depth, want_depth);
        assert_eq!(&v.audio[..8], &[-30.0, -31.0, -32.0, -33.0, -10.0, -11.0, -12.0, -13.0]);
        assert_eq!(v.state, &[3.0, 3.5, 1.0, 1.5]);
        let want_dones: Vec<u8> = (0..3).flat_map(|t| [dones[t * 4 + 3], dones[t * 4 + 1]]).collect();
        assert_eq!(v.dones, want_dones);
        assert_eq!(si.select(&[0, 1, 2, 3]).view().depth, si.seq().depth);
    }

    #[test]
    fn the_cache_computes_once_per_environment() {
        let (mut d, mut a, mut s) = (Vec::new(), Vec::new(), Vec::new());
        let dones = inputs(&mut d, &mut a, &mut s);
        let si = SegmentInputs::new(3, 4, &d, &a, &s, dones).unwrap();
        let calls = std::cell::Cell::new(0);
        let make = |x: f32| {
            calls.set(calls.get() + 1);
            Ok(vec![Arc::new(Tensor::scalar(x))])
        };
        let first = si.cached(2, || make(7.0)).unwrap()[0].clone();
        let again = si.cached(2, || make(8.0)).unwrap()[0].clone();
        assert!(Arc::ptr_eq(&first, &again));
        assert_eq!(calls.get(), 1);
        assert_eq!(si.cached(0, || make(9.0)).unwrap()[0].data(), &[9.0]);
        assert_eq!(calls.get(), 2);
        let err = si.cached(4, || make(1.0)).unwrap_err();
        assert_eq!(err.to_string(), "model config: environment 4 is not in a segment of 4 environments");
        assert!(si.check_envs(&[0, 3]).is_ok() && si.check_envs(&[0, 4]).is_err());
    }

    #[test]
    fn buffers_that_do_not_fit_the_rows_are_refused() {
        let (mut d, mut a, mut s) = (Vec::new(), Vec::new(), Vec::new());
        let dones = inputs(&mut d, &mut a, &mut s);
        assert!(matches!(
            SegmentInputs::new(3, 4, &d[1..], &a, &s, dones.clone()),
            Err(ModelError::Size { what: "depth", .. })
        ));
        assert!(matches!(
            SegmentInputs::new(3, 4, &d, &a, &s[1..], dones.clone()),
            Err(ModelError::Size { what: "state", .. })
        ));
        assert!(matches!(
            SegmentInputs::new(3, 4, &d, &a, &s, dones[1..].to_vec()),
            Err(ModelError::Size { what: "dones", .. })
        ));
        assert!(SegmentInputs::new(0, 4, &[1.0], &[], &s, Vec::new()).is_err());
        let empty = SegmentInputs::new(0, 4, &[], &[], &s, Vec::new()).unwrap();
        assert_eq!(empty.select(&[1]).view().depth.len(), 0);
    }
}
