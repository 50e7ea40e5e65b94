//! Policies of MASTAVN behind one [`Policy`] trait: the MAST transformer
//! ([`mast`]), its ablations, and the AV-Nav CNN+GRU baseline ([`avnav`]).
//!
//! Terms:
//! - **agent-step**: one agent's observation at one step: a depth image
//!   `[rows][cols]` and a binaural spectrogram `[freq][frames][2]`.
//! - **batch**: `envs × agents` agent-steps, env-major (`[env][agent]`).
//! - **temporal state**: a per-agent recurrent vector carried across steps
//!   and zeroed at episode start.
//! - **sequence**: `steps × envs × agents` agent-steps of one rollout segment,
//!   evaluated with back-propagation through time for training.

pub mod avnav;
pub mod bench;
pub mod inputs;
pub mod layers;
pub mod mast;
pub mod patches;

use mastavn_nn::{ParamStore, Tape, Tensor, Var};

pub use inputs::{SegmentInputs, SeqBuffers};

/// Number of actions (STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT).
pub const ACTIONS: usize = 4;

/// Errors of the model layer.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// An error from the tensor layer.
    #[error(transparent)]
    Nn(#[from] mastavn_nn::NnError),
    /// A configuration value that cannot work.
    #[error("model config: {0}")]
    Config(String),
    /// Buffers that do not match the observation spec.
    #[error("{what}: expected {expected} values, got {got}")]
    Size {
        /// Which buffer.
        what: &'static str,
        /// Values expected.
        expected: usize,
        /// Values given.
        got: usize,
    },
}

/// Result of the model layer.
pub type Result<T> = std::result::Result<T, ModelError>;

/// Shapes of one agent's observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ObsSpec {
    /// Depth image rows.
    pub depth_rows: usize,
    /// Depth image columns.
    pub depth_cols: usize,
    /// Spectrogram `[freq, frames, channels]`.
    pub audio: [usize; 3],
}

impl ObsSpec {
    /// Floats of one depth image.
    pub fn depth_len(&self) -> usize {
        self.depth_rows * self.depth_cols
    }
    /// Floats of one spectrogram.
    pub fn audio_len(&self) -> usize {
        self.audio.iter().product()
    }
}

/// One step of observations for a batch.
#[derive(Clone, Copy, Debug)]
pub struct StepObs<'a> {
    /// Environments.
    pub envs: usize,
    /// Depth, `envs × agents × depth_len`.
    pub depth: &'a [f32],
    /// Audio, `envs × agents × audio_len`.
    pub audio: &'a [f32],
}

/// A rollout segment for training.
#[derive(Clone, Copy, Debug)]
pub struct SeqObs<'a> {
    /// Steps.
    pub steps: usize,
    /// Environments.
    pub envs: usize,
    /// Depth, `steps × envs × agents × depth_len`.
    pub depth: &'a [f32],
    /// Audio, `steps × envs × agents × audio_len`.
    pub audio: &'a [f32],
    /// Temporal state at the segment start, `envs × agents × state_len`.
    pub state: &'a [f32],
    /// 1 where env `e`'s episode ended after step `t` (`steps × envs`): the
    /// state is zeroed before step `t + 1`.
    pub dones: &'a [u8],
}

/// Outputs of one batched step.
#[derive(Clone, Debug, Default)]
pub struct ActOut {
    /// Action logits, `envs × agents × ACTIONS`.
    pub logits: Vec<f32>,
    /// Values, `envs × agents`.
    pub values: Vec<f32>,
}

/// What every policy provides. Policies are `Send + Sync`: the learner runs the
/// data-parallel parts of a minibatch through one policy from several threads.
pub trait Policy: Send + Sync {
    /// Agents per environment.
    fn agents(&self) -> usize;
    /// Observation shapes.
    fn obs_spec(&self) -> ObsSpec;
    /// Floats of one agent's temporal state.
    fn state_len(&self) -> usize;
    /// The parameters (checkpoint keys are their names).
    fn params(&self) -> &ParamStore;
    /// The parameters, mutably (optimiser steps).
    fn params_mut(&mut self) -> &mut ParamStore;
    /// One batched step without gradients: writes logits and values and
    /// replaces `state` (`envs × agents × state_len`) with the new state.
    fn act(&self, obs: &StepObs<'_>, state: &mut [f32], out: &mut ActOut) -> Result<()>;
    /// A sequence on `tape` for training with the parameters in `store`
    /// (this policy's own, or a copy being optimised): logits
    /// `[steps·envs·agents, 4]` and values `[steps·envs·agents]`, rows in
    /// `[step][env][agent]` order.
    fn evaluate<'a>(
        &self,
        tape: &mut Tape<'a>,
        store: &'a ParamStore,
        seq: &SeqObs<'_>,
    ) -> Result<(Var, Var)>;
    /// Fills `inputs`' cache for every environment, before [`Policy::evaluate_envs`]
    /// reads it from several threads (MAST: its patch matrices), with the buffers
    /// made on the calling thread and the work spread over `threads` threads. The
    /// default leaves the cache empty.
    fn prepare(&self, _inputs: &SegmentInputs<'_>, _threads: usize) -> Result<()> {
        Ok(())
    }
    /// [`Policy::evaluate`] of environments `envs` (indices into `inputs`, in that
    /// order) of a whole segment: the same outputs, bit for bit. The learner calls it
    /// for every part of every minibatch of an update with one `inputs`, so a policy
    /// may keep what it derives from an environment's observations alone in `inputs`'
    /// cache (MAST: its patch matrices, cut once per update instead of once per
    /// epoch). The default copies the environments out ([`SegmentInputs::select`])
    /// and calls `evaluate`.
    fn evaluate_envs<'a>(
        &self,
        tape: &mut Tape<'a>,
        store: &'a ParamStore,
        inputs: &SegmentInputs<'_>,
        envs: &[usize],
    ) -> Result<(Var, Var)> {
        inputs.check_envs(envs)?;
        let seq = inputs.select(envs);
        self.evaluate(tape, store, &seq.view())
    }
}

/// Workspaces of the tape-free step for callers on several threads at once
/// (an actor acting on parts of its batch in parallel): a call takes one,
/// a fresh one only if every pooled one is in use, and gives it back, so
/// once each thread's has grown to its batch nothing is allocated.
/// Buffers are overwritten before every read, so a workspace left by a
/// panic (a poisoned lock) is still fine to use.
#[derive(Debug, Default)]
pub(crate) struct WorkspacePool<W>(std::sync::Mutex<Vec<W>>);

impl<W: Default> WorkspacePool<W> {
    pub(crate) fn with<R>(&self, f: impl FnOnce(&mut W) -> R) -> R {
        let taken = self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).pop();
        let mut ws = taken.unwrap_or_default();
        let r = f(&mut ws);
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push(ws);
        r
    }

    /// `f` of every pooled workspace, summed.
    #[cfg(test)]
    pub(crate) fn sum(&self, f: impl Fn(&W) -> usize) -> usize {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).iter().map(f).sum()
    }
}

pub(crate) fn check_len(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected != got {
        return Err(ModelError::Size { what, expected, got });
    }
    Ok(())
}

/// Runs one recurrent `step` without gradients from `state` (`bn ×
/// state_len`), writes logits and values into `out` and the new state back
/// into `state`; returns whatever else the step produced.
pub(crate) fn act_once<'a, X>(
    state: &mut [f32],
    bn: usize,
    state_len: usize,
    out: &mut ActOut,
    step: impl FnOnce(&mut Tape<'a>, Var) -> Result<(Var, Var, Var, X)>,
) -> Result<X> {
    check_len("state", bn * state_len, state.len())?;
    let mut t = Tape::no_grad();
    let h = t.constant(Tensor::from_vec(&[bn, state_len], state.to_vec())?);
    let (logits, values, new_state, extra) = step(&mut t, h)?;
    out.logits.clear();
    out.logits.extend_from_slice(t.value(logits).data());
    out.values.clear();
    out.values.extend_from_slice(t.value(values).data());
    state.copy_from_slice(t.value(new_state).data());
    Ok(extra)
}

/// Unrolls a recurrent `step` over `seq` for back-propagation through
/// time: the state starts at `seq.state`, is zeroed for environments whose
/// episode ended, and logits `[steps·bn, 4]` / values `[steps·bn]` are
/// concatenated in `[step][env][agent]` order.
pub(crate) fn unroll<'a>(
    t: &mut Tape<'a>,
    seq: &SeqObs<'_>,
    agents: usize,
    state_len: usize,
    spec: ObsSpec,
    mut step: impl FnMut(&mut Tape<'a>, &StepObs<'_>, Var) -> Result<(Var, Var, Var)>,
) -> Result<(Var, Var)> {
    let bn = seq.envs * agents;
    check_len("state", bn * state_len, seq.state.len())?;
    check_len("dones", seq.steps * seq.envs, seq.dones.len())?;
    let (dl, al) = (bn * spec.depth_len(), bn * spec.audio_len());
    let mut state = t.constant(Tensor::from_vec(&[bn, state_len], seq.state.to_vec())?);
    let mut logits = Vec::with_capacity(seq.steps);
    let mut values = Vec::with_capacity(seq.steps);
    for k in 0..seq.steps {
        let obs = StepObs {
            envs: seq.envs,
            depth: &seq.depth[k * dl..(k + 1) * dl],
            audio: &seq.audio[k * al..(k + 1) * al],
        };
        let (lg, v, s) = step(t, &obs, state)?;
        logits.push(lg);
        values.push(v);
        state = reset_ended(t, s, &seq.dones[k * seq.envs..(k + 1) * seq.envs], agents)?;
    }
    let logits = t.concat(&logits, 0)?;
    let values = t.concat(&values, 0)?;
    Ok((logits, t.reshape(values, &[seq.steps * bn])?))
}

/// The recurrent state `[envs·agents, state_len]` after one step, with the
/// rows of the environments whose episode just ended (`dones[env] != 0`)
/// zeroed; `state` itself when none ended.
pub(crate) fn reset_ended<'a>(t: &mut Tape<'a>, state: Var, dones: &[u8], agents: usize) -> Result<Var> {
    if dones.iter().all(|&x| x == 0) {
        return Ok(state);
    }
    let dims = t.shape(state).to_vec();
    let (bn, state_len) = (dims[0], dims[1]);
    let per_env = agents * state_len;
    let keep: Vec<f32> =
        (0..bn * state_len).map(|i| if dones[i / per_env] != 0 { 0.0 } else { 1.0 }).collect();
    let keep = t.constant(Tensor::from_vec(&[bn, state_len], keep)?);
    Ok(t.mul(state, keep)?)
}
