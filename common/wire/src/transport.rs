//! Rollouts over iceoryx2: one publish–subscribe service of `[f32]`
//! samples with a [`RolloutHeader`] user header, and an event service the
//! sender notifies after each sample, so the receiver blocks in a timed wait
//! instead of polling.
//!
//! Service sizing: overflow is off (a rollout is never overwritten); when the
//! learner's buffer is full the sender's `send` retries until delivered,
//! which is what a synchronous learner wants, unless the sender's stop flag
//! is set ([`RolloutSender::create_stoppable`]): then it gives the sample up
//! and returns [`TransportError::Stopped`], so that a shutting-down actor
//! never hangs on a learner that has stopped reading. A send that reached no
//! receiver (none attached) is reported, not counted as delivered. A sample
//! lives in the sender's shared memory: a sender must stay alive until its
//! samples are received.

use std::collections::HashMap;
use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::BackpressureAction;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;

use crate::layout::{validate_on, Reject, RolloutDims, RolloutHeader, RolloutLayout, MAGIC};
use crate::run_hash;

/// Errors of the transport, naming the operation that failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {op}: {detail}")]
    Ipc {
        /// What was being done.
        op: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// A run id that cannot be part of a service name.
    #[error("run id `{0}` must be 1..=64 characters of [A-Za-z0-9_-]")]
    RunId(String),
    /// The stop flag was set while the receiver's queue was full; the
    /// rollout was given up.
    #[error("rollout given up: stopping while the learner's queue was full")]
    Stopped,
}

pub(crate) fn ipc<E: std::fmt::Debug>(op: &'static str) -> impl FnOnce(E) -> TransportError {
    move |e| TransportError::Ipc { op, detail: format!("{e:?}") }
}

fn check_run_id(run_id: &str) -> Result<(), TransportError> {
    let ok = !run_id.is_empty()
        && run_id.len() <= 64
        && run_id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(TransportError::RunId(run_id.to_string()))
    }
}

/// Names of one of a run's services, `mastavn/<run id>/<what>`, and of its
/// wake-up event service, `mastavn/<run id>/<what>.ready`.
pub(crate) fn service_names(run_id: &str, what: &str) -> Result<(ServiceName, ServiceName), TransportError> {
    check_run_id(run_id)?;
    let data = format!("mastavn/{run_id}/{what}").as_str().try_into().map_err(ipc("service name"))?;
    let event = format!("mastavn/{run_id}/{what}.ready").as_str().try_into().map_err(ipc("service name"))?;
    Ok((data, event))
}

type RolloutPublisher = Publisher<ipc::Service, [f32], RolloutHeader>;
type RolloutService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [f32], RolloutHeader>;
type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;
type RolloutSubscriber = Subscriber<ipc::Service, [f32], RolloutHeader>;
type RolloutSample = iceoryx2::sample::Sample<ipc::Service, [f32], RolloutHeader>;

/// Builds both services (publish–subscribe and event) for a run.
fn open_services(
    node: &Node<ipc::Service>,
    run_id: &str,
    max_senders: usize,
    buffer: usize,
) -> Result<(RolloutService, EventService), TransportError> {
    let (data, event) = service_names(run_id, "rollouts")?;
    let pubsub = node
        .service_builder(&data)
        .publish_subscribe::<[f32]>()
        .user_header::<RolloutHeader>()
        .max_publishers(max_senders)
        .max_subscribers(1)
        .subscriber_max_buffer_size(buffer)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .enable_safe_overflow(false)
        .open_or_create()
        .map_err(ipc("open rollout service"))?;
    let ev = node
        .service_builder(&event)
        .event()
        .max_notifiers(max_senders)
        .open_or_create()
        .map_err(ipc("open rollout event service"))?;
    Ok((pubsub, ev))
}

/// Sleeps on `listener` until a notification arrives (draining them all) or `deadline`
/// passes: `true` when notified, so that the caller looks again, `false` when the time is
/// up. A signal (the daemon's SIGTERM) ends the wait early as if the time were up, so that
/// the caller checks its stop flag.
pub(crate) fn sleep_until_notified(
    listener: &Listener<ipc::Service>,
    deadline: Instant,
    what: &'static str,
) -> Result<bool, TransportError> {
    let now = Instant::now();
    if now >= deadline {
        return Ok(false);
    }
    match listener.timed_wait(|_| {}, deadline - now) {
        Ok(_) => Ok(true),
        Err(ListenerWaitError::InterruptSignal) => Ok(false),
        Err(e) => Err(ipc(what)(e)),
    }
}

/// Nanoseconds since the Unix epoch.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// The actor's end.
pub struct RolloutSender {
    _node: Node<ipc::Service>,
    publisher: RolloutPublisher,
    notifier: Notifier<ipc::Service>,
    run: u64,
    actor: u32,
    seq: u64,
    layout: RolloutLayout,
    stop: Option<Arc<AtomicBool>>,
    /// Payload addresses of the samples whose memory this sender has
    /// initialised (zeroed on their first [`RolloutSender::loan_overwrite_on`]).
    written: Vec<usize>,
}

/// Episode counts a sender reports with a rollout.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SegmentStats {
    /// Episodes finished.
    pub episodes: u32,
    /// Of which successful.
    pub successes: u32,
    /// Sum of their SPL.
    pub spl_sum: f32,
}

impl RolloutSender {
    /// Joins run `run_id` as actor `actor` sending rollouts of `dims`;
    /// `max_senders` and `buffer` must match the receiver's. A send to a
    /// full queue waits until the receiver takes a sample.
    pub fn create(
        run_id: &str,
        actor: u32,
        dims: RolloutDims,
        max_senders: usize,
        buffer: usize,
    ) -> Result<Self, TransportError> {
        Self::build(run_id, actor, dims, max_senders, buffer, None)
    }

    /// [`RolloutSender::create`] whose sends to a full queue give up with
    /// [`TransportError::Stopped`] once `stop` is set.
    pub fn create_stoppable(
        run_id: &str,
        actor: u32,
        dims: RolloutDims,
        max_senders: usize,
        buffer: usize,
        stop: Arc<AtomicBool>,
    ) -> Result<Self, TransportError> {
        Self::build(run_id, actor, dims, max_senders, buffer, Some(stop))
    }

    fn build(
        run_id: &str,
        actor: u32,
        dims: RolloutDims,
        max_senders: usize,
        buffer: usize,
        stop: Option<Arc<AtomicBool>>,
    ) -> Result<Self, TransportError> {
        let node = NodeBuilder::new().create::<ipc::Service>().map_err(ipc("create node"))?;
        let (pubsub, ev) = open_services(&node, run_id, max_senders, buffer)?;
        let layout = RolloutLayout::new(dims);
        let mut builder = pubsub
            .publisher_builder()
            .initial_max_slice_len(layout.len)
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered);
        if let Some(stop) = stop.clone() {
            // Called between retries while the queue is full.
            builder = builder.set_backpressure_handler(move |_: &iceoryx2::port::BackpressureInfo| {
                if stop.load(Ordering::Relaxed) {
                    BackpressureAction::DiscardDataAndFail
                } else {
                    BackpressureAction::Retry
                }
            });
        }
        let publisher = builder.create().map_err(ipc("create publisher"))?;
        let notifier = ev.notifier_builder().create().map_err(ipc("create notifier"))?;
        Ok(RolloutSender {
            _node: node,
            publisher,
            notifier,
            run: run_hash(run_id),
            actor,
            seq: 0,
            layout,
            stop,
            written: Vec::new(),
        })
    }

    /// The payload layout.
    pub fn layout(&self) -> &RolloutLayout {
        &self.layout
    }

    /// Loans a sample (its payload zeroed) to be filled in place, for
    /// example by collecting a segment straight into it, and then sent with
    /// [`RolloutLoan::send`]. Dropping the loan returns the sample unsent.
    pub fn loan(&mut self) -> Result<RolloutLoan<'_>, TransportError> {
        self.loan_on(1)
    }

    /// [`RolloutSender::loan`] with the payload zeroed on `threads` threads
    /// (the calling one and `threads − 1` scoped ones, each a contiguous
    /// share): a rollout of the training presets is tens of MB, and zeroing
    /// it on one thread leaves an actor's other cores idle for milliseconds.
    pub fn loan_on(&mut self, threads: usize) -> Result<RolloutLoan<'_>, TransportError> {
        let mut sample =
            self.publisher.loan_slice_uninit(self.layout.len).map_err(ipc("loan rollout sample"))?;
        zero_on(sample.payload_mut(), threads);
        // SAFETY: `zero_on` wrote every element of the payload.
        let sample = unsafe { sample.assume_init() };
        Ok(RolloutLoan { sender: self, sample })
    }

    /// A loan for a caller that writes every float of the payload before
    /// sending it (as [`RolloutSender::send`]'s `fill` must): the payload
    /// holds zeros the first time this sender loans that sample's memory
    /// (zeroed on `threads` threads, as by [`RolloutSender::loan_on`]) and
    /// afterwards whatever this sender last wrote there — a rollout it sent
    /// or gave up. It saves a pass over the sample per rollout: milliseconds
    /// of an actor's time on its cores, between receiving weights and
    /// starting to collect.
    pub fn loan_overwrite_on(&mut self, threads: usize) -> Result<RolloutLoan<'_>, TransportError> {
        let mut sample =
            self.publisher.loan_slice_uninit(self.layout.len).map_err(ipc("loan rollout sample"))?;
        let at = sample.payload_mut().as_ptr() as usize;
        if !self.written.contains(&at) {
            zero_on(sample.payload_mut(), threads);
            self.written.push(at);
        }
        // SAFETY: every element of this memory was written, by `zero_on`
        // now or on an earlier loan of the same sample; only this sender
        // writes its samples (receivers get read-only views), and every
        // loan has the same length.
        let sample = unsafe { sample.assume_init() };
        Ok(RolloutLoan { sender: self, sample })
    }

    /// Loans a sample, lets `fill` write the payload in place (every float,
    /// laid out by [`RolloutSender::layout`]), sends it and wakes the
    /// receiver. Returns the sequence number used, or `None` when no
    /// receiver was attached (the sample is dropped; the number is used
    /// again by the next send).
    pub fn send(
        &mut self,
        weight_version: u64,
        stats: SegmentStats,
        fill: impl FnOnce(&mut [f32]),
    ) -> Result<Option<u64>, TransportError> {
        let mut loan = self.loan()?;
        fill(loan.payload_mut());
        loan.send(weight_version, stats)
    }

    /// Like [`RolloutSender::send`] with full control of the header (tests
    /// use it to forge malformed rollouts).
    pub fn send_with_header(
        &mut self,
        fill: impl FnOnce(&mut [f32]),
        edit: impl FnOnce(&mut RolloutHeader),
    ) -> Result<Option<u64>, TransportError> {
        let mut loan = self.loan()?;
        fill(loan.payload_mut());
        loan.send_edited(edit)
    }
}

/// Writes 0.0 into every element of `payload`, cut into `threads`
/// contiguous shares done at once (the first on this thread).
fn zero_on(payload: &mut [MaybeUninit<f32>], threads: usize) {
    let share = payload.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        let mut shares = payload.chunks_mut(share);
        let first = shares.next();
        for rest in shares {
            s.spawn(move || rest.fill(MaybeUninit::new(0.0)));
        }
        if let Some(first) = first {
            first.fill(MaybeUninit::new(0.0));
        }
    });
}

/// A loaned rollout sample being filled ([`RolloutSender::loan`]).
pub struct RolloutLoan<'s> {
    sender: &'s mut RolloutSender,
    sample: SampleMut<ipc::Service, [f32], RolloutHeader>,
}

impl RolloutLoan<'_> {
    /// The payload, in shared memory, laid out by the sender's layout.
    pub fn payload_mut(&mut self) -> &mut [f32] {
        self.sample.payload_mut()
    }

    /// Writes the header (the sender's run, actor and next sequence number,
    /// `weight_version`, `stats`), sends the sample and wakes the receiver:
    /// [`RolloutSender::send`]'s result.
    pub fn send(self, weight_version: u64, stats: SegmentStats) -> Result<Option<u64>, TransportError> {
        self.send_edited(|h| {
            h.weight_version = weight_version;
            h.episodes = stats.episodes;
            h.successes = stats.successes;
            h.spl_sum = stats.spl_sum;
        })
    }

    fn send_edited(mut self, edit: impl FnOnce(&mut RolloutHeader)) -> Result<Option<u64>, TransportError> {
        let sender = self.sender;
        let seq = sender.seq;
        let header = self.sample.user_header_mut();
        *header = RolloutHeader {
            magic: MAGIC,
            run: sender.run,
            actor: sender.actor,
            seq,
            dims: sender.layout.dims,
            payload_len: sender.layout.len as u64,
            ..RolloutHeader::default()
        };
        edit(header);
        header.sent_ns = now_ns();
        match self.sample.send() {
            Ok(0) => return Ok(None),
            Ok(_) => {}
            // Given up by the handler (`UnableToDeliver`), or the wait for
            // room interrupted by the stopping signal itself (iceoryx2
            // reports EINTR as `InternalError`).
            Err(_) if sender.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed)) => {
                return Err(TransportError::Stopped)
            }
            Err(e) => return Err(ipc("send rollout")(e)),
        }
        sender.notifier.notify().map_err(ipc("notify"))?;
        sender.seq += 1;
        Ok(Some(seq))
    }
}

/// A received rollout that passed validation, read in place in shared memory
/// ([`RolloutReceiver::receive_held`]); dropping it releases the sample.
pub struct ReceivedRollout {
    sample: RolloutSample,
}

impl ReceivedRollout {
    /// The header.
    pub fn header(&self) -> &RolloutHeader {
        self.sample.user_header()
    }

    /// The payload, laid out by the receiver's [`RolloutLayout`].
    pub fn payload(&self) -> &[f32] {
        self.sample.payload()
    }
}

/// The learner's end.
pub struct RolloutReceiver {
    _node: Node<ipc::Service>,
    subscriber: RolloutSubscriber,
    listener: Listener<ipc::Service>,
    run: u64,
    dims: RolloutDims,
    rejected: HashMap<Reject, u64>,
    threads: usize,
}

impl RolloutReceiver {
    /// Listens for run `run_id`'s rollouts of `dims`, from up to
    /// `max_senders` actors, holding up to `buffer` unread samples.
    pub fn create(
        run_id: &str,
        dims: RolloutDims,
        max_senders: usize,
        buffer: usize,
    ) -> Result<Self, TransportError> {
        let node = NodeBuilder::new().create::<ipc::Service>().map_err(ipc("create node"))?;
        let (pubsub, ev) = open_services(&node, run_id, max_senders, buffer)?;
        let subscriber = pubsub.subscriber_builder().create().map_err(ipc("create subscriber"))?;
        let listener = ev.listener_builder().create().map_err(ipc("create listener"))?;
        Ok(RolloutReceiver {
            _node: node,
            subscriber,
            listener,
            run: run_hash(run_id),
            dims,
            rejected: HashMap::new(),
            threads: 1,
        })
    }

    /// Scans each sample's payload for NaN and infinity on `threads`
    /// threads ([`crate::validate_on`]); one unless set.
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads.max(1);
        self
    }

    /// Waits up to `timeout` for the next valid rollout and hands its header
    /// and payload, in shared memory, to `read`; returns its header, or
    /// `None` on timeout. Invalid samples are counted ([`Self::rejected`])
    /// and dropped unread.
    pub fn receive(
        &mut self,
        timeout: Duration,
        mut read: impl FnMut(&RolloutHeader, &[f32]),
    ) -> Result<Option<RolloutHeader>, TransportError> {
        Ok(self.receive_held(timeout)?.map(|r| {
            read(r.header(), r.payload());
            *r.header()
        }))
    }

    /// [`RolloutReceiver::receive`] that hands out the valid rollout itself,
    /// still in shared memory, for as long as the caller holds it (the
    /// learner trains on one actor's rollout in place). The receiver borrows
    /// one sample at a time: receiving again while holding one fails.
    pub fn receive_held(&mut self, timeout: Duration) -> Result<Option<ReceivedRollout>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            while let Some(sample) = self.subscriber.receive().map_err(ipc("receive rollout"))? {
                let header = *sample.user_header();
                match validate_on(&header, sample.payload(), self.run, &self.dims, self.threads) {
                    Ok(()) => return Ok(Some(ReceivedRollout { sample })),
                    Err(why) => *self.rejected.entry(why).or_insert(0) += 1,
                }
            }
            if !sleep_until_notified(&self.listener, deadline, "wait for rollouts")? {
                return Ok(None);
            }
        }
    }

    /// Rejected samples by reason.
    pub fn rejected(&self) -> &HashMap<Reject, u64> {
        &self.rejected
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_on_writes_every_element_for_any_thread_count() {
        for len in [0, 1, 5, 4096, 10_001] {
            for threads in [0, 1, 2, 3, 7, 20_000] {
                let mut v = vec![MaybeUninit::new(f32::NAN); len];
                zero_on(&mut v, threads);
                // SAFETY: every element was initialised by `vec!` (and then by `zero_on`).
                assert!(v.iter().all(|x| unsafe { x.assume_init() } == 0.0), "len {len}, threads {threads}");
            }
        }
    }
}
