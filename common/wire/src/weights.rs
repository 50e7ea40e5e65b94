//! Weights broadcast: the learner's parameters, one shared-memory sample per
//! new version, read by every actor.
//!
//! - **parameter vector**: all of the policy's parameters flattened into one
//!   `[f32]` in an order both ends agree on (the parameter store's order); its
//!   length is the **parameter count**.
//! - **weight version**: the number the learner gives each parameter vector it
//!   publishes: from 1, strictly increasing within a run (0 means "none yet").
//!   An actor stamps every rollout with the version its behaviour policy had
//!   ([`crate::RolloutHeader::weight_version`]); policy lag is measured in it.
//! - **weights sample**: one iceoryx2 sample of service
//!   `mastavn/<run id>/weights`: a [`WeightsHeader`] and the parameter vector.
//!   The learner writes the vector straight into the loaned sample and sends
//!   it once; every subscriber reads the same shared memory, so a broadcast to
//!   K actors costs one write, not K. Each send also notifies the event
//!   service `mastavn/<run id>/weights.ready`, so a waiting actor sleeps
//!   instead of polling.
//! - **newest only**: each subscriber's queue holds one sample and a new one
//!   replaces an unread one (iceoryx2 safe overflow), so a slow actor never
//!   blocks the learner and never sees anything but the newest version. The
//!   publisher keeps a history of one sample, so an actor that connects late
//!   still gets the current version. iceoryx2 delivers history from the
//!   publisher's side only, when it sends or updates its connections: the
//!   learner calls [`WeightsPublisher::serve_new_subscribers`] whenever it
//!   wakes up.
//!
//! No checksum: a sent sample is immutable (the publisher gives up its
//! mutable handle on `send`, subscribers map it read-only, and its memory
//! returns to the publisher's pool only once every reader released it), so
//! there is no torn or half-written vector to detect; a vector that is wrong
//! at the source would carry a matching checksum anyway. What can go wrong,
//! another run's sample, another model's length, an old version, a diverged
//! update with NaN/inf, the header and the finiteness scan catch, at no extra
//! pass on the learner's side.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniqueSubscriberId;
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;

use crate::layout::Reject;
use crate::run_hash;
use crate::transport::{ipc, now_ns, service_names, sleep_until_notified, TransportError};

/// First field of every weights header: "MASTAVNW" in ASCII (a rollout's is
/// [`crate::MAGIC`]).
pub const WEIGHTS_MAGIC: u64 = u64::from_le_bytes(*b"MASTAVNW");

/// The header of a weights sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
pub struct WeightsHeader {
    /// [`WEIGHTS_MAGIC`].
    pub magic: u64,
    /// [`crate::run_hash`] of the run id.
    pub run: u64,
    /// Weight version, from 1.
    pub version: u64,
    /// Floats in the payload (the parameter count).
    pub param_count: u64,
    /// Learner updates done when these weights were made.
    pub updates: u64,
    /// Environment steps trained on by then.
    pub env_steps: u64,
    /// Wall-clock send time, [`now_ns`].
    pub sent_ns: u64,
}

/// Training counters the learner sends with each version (actors show
/// them and a restarted actor resumes its schedules from them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct WeightsCounters {
    /// Learner updates done.
    pub updates: u64,
    /// Environment steps trained on.
    pub env_steps: u64,
}

/// A version a subscriber accepted and copied out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WeightsUpdate {
    /// Its weight version.
    pub version: u64,
    /// The learner's counters at that version.
    pub counters: WeightsCounters,
    /// When it was sent, [`now_ns`].
    pub sent_ns: u64,
}

/// Errors of the weights service.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// An iceoryx2 call failed or the run id is unusable.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The learner has not created the run's weights service yet.
    #[error("no weights service for run `{run_id}` yet (the learner creates it)")]
    NotPublished {
        /// The run.
        run_id: String,
    },
    /// Creating the publisher failed, typically for lack of shared memory.
    #[error(
        "creating the weights publisher ({samples} samples, {needed_bytes} bytes of shared memory): {detail}"
    )]
    Publisher {
        /// Samples the publisher preallocates.
        samples: usize,
        /// Bytes of shared memory they need.
        needed_bytes: usize,
        /// iceoryx2's error.
        detail: String,
    },
    /// A publish whose version does not exceed the previous one.
    #[error("weight version {version} is not newer than the last published, {last}")]
    VersionNotNewer {
        /// Version asked for.
        version: u64,
        /// Last version published.
        last: u64,
    },
    /// A caller buffer of the wrong length.
    #[error("parameter buffer holds {got} floats, the parameter vector {expected}")]
    BufferLength {
        /// The parameter count.
        expected: usize,
        /// The buffer's length.
        got: usize,
    },
    /// A parameter count or subscriber count of zero.
    #[error("{what} must be at least 1")]
    Zero {
        /// Which one.
        what: &'static str,
    },
}

/// Checks a received weights sample against the run, the parameter count
/// and the newest version already held (`held`, 0 for none).
pub fn validate_weights(
    header: &WeightsHeader,
    payload: &[f32],
    run: u64,
    params_len: usize,
    held: u64,
) -> Result<(), Reject> {
    if header.magic != WEIGHTS_MAGIC {
        return Err(Reject::Magic);
    }
    if header.run != run {
        return Err(Reject::ForeignRun);
    }
    if header.param_count != params_len as u64 || payload.len() != params_len {
        return Err(Reject::Length);
    }
    if header.version <= held {
        return Err(Reject::StaleVersion);
    }
    if !payload.iter().all(|v| v.is_finite()) {
        return Err(Reject::NonFinite);
    }
    Ok(())
}

type WeightsService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [f32], WeightsHeader>;

/// Samples a publisher preallocates (iceoryx2's rule): every subscriber's
/// queue plus what it may hold while reading, the history and the
/// publisher's own loan. As this service is set up, `2 · max_subscribers + 2`.
fn preallocated_samples(service: &WeightsService) -> usize {
    let c = service.static_config();
    c.max_subscribers() * (c.subscriber_max_buffer_size() + c.subscriber_max_borrowed_samples())
        + c.history_size()
        + 1
}

/// The learner's end: publishes each new version once.
pub struct WeightsPublisher {
    _node: Node<ipc::Service>,
    service: WeightsService,
    publisher: Publisher<ipc::Service, [f32], WeightsHeader>,
    notifier: Notifier<ipc::Service>,
    run: u64,
    params_len: usize,
    version: u64,
    samples: usize,
    /// Subscribers already served, to notice new ones.
    served: Vec<UniqueSubscriberId>,
}

impl WeightsPublisher {
    /// Creates (or reopens, for a restarted learner) run `run_id`'s weights
    /// service for parameter vectors of `params_len` floats, read by up to
    /// `max_subscribers` actors (leave room for an actor being restarted).
    /// Preallocates [`Self::shared_memory_bytes`] of shared memory.
    pub fn create(run_id: &str, params_len: usize, max_subscribers: usize) -> Result<Self, WeightsError> {
        if params_len == 0 {
            return Err(WeightsError::Zero { what: "parameter count" });
        }
        if max_subscribers == 0 {
            return Err(WeightsError::Zero { what: "max subscribers" });
        }
        let (data, event) = service_names(run_id, "weights")?;
        let node = NodeBuilder::new().create::<ipc::Service>().map_err(ipc("create node"))?;
        let service = node
            .service_builder(&data)
            .publish_subscribe::<[f32]>()
            .user_header::<WeightsHeader>()
            .max_publishers(1)
            .max_subscribers(max_subscribers)
            .max_nodes(max_subscribers + 1)
            .subscriber_max_buffer_size(1)
            .subscriber_max_borrowed_samples(1)
            .history_size(1)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(ipc("open weights service"))?;
        let events = node
            .service_builder(&event)
            .event()
            .max_notifiers(1)
            .max_listeners(max_subscribers)
            .max_nodes(max_subscribers + 1)
            .open_or_create()
            .map_err(ipc("open weights event service"))?;
        // A reopened service may be sized for more subscribers than asked.
        let samples = preallocated_samples(&service);
        let needed_bytes = samples * (params_len * 4 + std::mem::size_of::<WeightsHeader>());
        // With safe overflow on, a full queue drops its oldest sample: `send`
        // never waits for a slow subscriber, whatever the backpressure setting.
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(params_len)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| WeightsError::Publisher { samples, needed_bytes, detail: format!("{e:?}") })?;
        let notifier = events.notifier_builder().create().map_err(ipc("create weights notifier"))?;
        Ok(WeightsPublisher {
            _node: node,
            service,
            publisher,
            notifier,
            run: run_hash(run_id),
            params_len,
            version: 0,
            samples,
            served: Vec::new(),
        })
    }

    /// Floats per parameter vector.
    pub fn params_len(&self) -> usize {
        self.params_len
    }

    /// The last version published (0 before the first).
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Shared memory the publisher preallocated, in bytes (payloads and
    /// headers; iceoryx2's own bookkeeping comes on top).
    pub fn shared_memory_bytes(&self) -> usize {
        self.samples * (self.params_len * 4 + std::mem::size_of::<WeightsHeader>())
    }

    /// Subscribers connected now.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Publishes `version` (greater than the last one): loans one sample,
    /// lets `fill` write the whole parameter vector into it in place, sends
    /// it to every subscriber and wakes them. Returns how many subscribers
    /// it reached.
    pub fn publish(
        &mut self,
        version: u64,
        counters: WeightsCounters,
        fill: impl FnOnce(&mut [f32]),
    ) -> Result<usize, WeightsError> {
        self.publish_with_header(version, counters, fill, |_| {})
    }

    /// Like [`WeightsPublisher::publish`] with the last word on the header
    /// (tests use it to forge malformed samples).
    pub fn publish_with_header(
        &mut self,
        version: u64,
        counters: WeightsCounters,
        fill: impl FnOnce(&mut [f32]),
        edit: impl FnOnce(&mut WeightsHeader),
    ) -> Result<usize, WeightsError> {
        if version <= self.version {
            return Err(WeightsError::VersionNotNewer { version, last: self.version });
        }
        let sample = self.publisher.loan_slice_uninit(self.params_len).map_err(ipc("loan weights sample"))?;
        // Zeroing first keeps `fill`'s `&mut [f32]` sound over memory that
        // Rust counts as uninitialised; it is a memset, not a copy.
        let mut sample = sample.write_from_fn(|_| 0.0);
        fill(sample.payload_mut());
        let header = sample.user_header_mut();
        *header = WeightsHeader {
            magic: WEIGHTS_MAGIC,
            run: self.run,
            version,
            param_count: self.params_len as u64,
            updates: counters.updates,
            env_steps: counters.env_steps,
            sent_ns: 0,
        };
        edit(header);
        header.sent_ns = now_ns();
        // `send` updates the connections, serving every subscriber that had
        // registered before it (the snapshot is taken first, so one that
        // registers in between counts as new in `serve_new_subscribers`).
        let served = self.subscriber_ids();
        let reached = sample.send().map_err(ipc("send weights"))?;
        self.version = version;
        self.served = served;
        self.notifier.notify().map_err(ipc("notify weights"))?;
        Ok(reached)
    }

    /// Hands the current version to subscribers that connected since the
    /// last publish (iceoryx2 delivers history only from the publisher's
    /// side) and wakes them. Cheap when nothing changed: call it whenever
    /// the learner wakes up. Returns the number of subscribers connected.
    pub fn serve_new_subscribers(&mut self) -> Result<usize, WeightsError> {
        let now = self.subscriber_ids();
        if now.iter().any(|id| !self.served.contains(id)) {
            self.publisher.update_connections().map_err(ipc("update weights connections"))?;
            if self.version > 0 {
                self.notifier.notify().map_err(ipc("notify weights"))?;
            }
        }
        let n = now.len();
        self.served = now;
        Ok(n)
    }

    fn subscriber_ids(&self) -> Vec<UniqueSubscriberId> {
        let mut ids = Vec::new();
        self.service.dynamic_config().list_subscribers(|s| {
            ids.push(s.subscriber_id);
            CallbackProgression::Continue
        });
        ids
    }
}

/// An actor's end: picks up the newest version.
pub struct WeightsSubscriber {
    _node: Node<ipc::Service>,
    subscriber: Subscriber<ipc::Service, [f32], WeightsHeader>,
    listener: Listener<ipc::Service>,
    run: u64,
    params_len: usize,
    newest: Option<WeightsUpdate>,
    rejected: HashMap<Reject, u64>,
}

impl WeightsSubscriber {
    /// Connects to run `run_id`'s weights service, expecting parameter
    /// vectors of `params_len` floats. The learner owns the service and sizes
    /// it: before it exists this fails with [`WeightsError::NotPublished`]
    /// (retry).
    pub fn create(run_id: &str, params_len: usize) -> Result<Self, WeightsError> {
        if params_len == 0 {
            return Err(WeightsError::Zero { what: "parameter count" });
        }
        let (data, event) = service_names(run_id, "weights")?;
        let not_published = || WeightsError::NotPublished { run_id: run_id.to_string() };
        let node = NodeBuilder::new().create::<ipc::Service>().map_err(ipc("create node"))?;
        // Opening checks the newest-only semantics this end relies on.
        let service = match node
            .service_builder(&data)
            .publish_subscribe::<[f32]>()
            .user_header::<WeightsHeader>()
            .subscriber_max_buffer_size(1)
            .history_size(1)
            .enable_safe_overflow(true)
            .open()
        {
            Err(PublishSubscribeOpenError::DoesNotExist) => return Err(not_published()),
            r => r.map_err(ipc("open weights service"))?,
        };
        let events = match node.service_builder(&event).event().open() {
            Err(EventOpenError::DoesNotExist) => return Err(not_published()),
            r => r.map_err(ipc("open weights event service"))?,
        };
        // The listener exists before the first drain, so no notification
        // can fall between a drain and a wait.
        let listener = events.listener_builder().create().map_err(ipc("create weights listener"))?;
        let subscriber =
            service.subscriber_builder().buffer_size(1).create().map_err(ipc("create weights subscriber"))?;
        Ok(WeightsSubscriber {
            _node: node,
            subscriber,
            listener,
            run: run_hash(run_id),
            params_len,
            newest: None,
            rejected: HashMap::new(),
        })
    }

    /// Floats per parameter vector.
    pub fn params_len(&self) -> usize {
        self.params_len
    }

    /// The newest version accepted so far (0 for none).
    pub fn version(&self) -> u64 {
        self.newest.map_or(0, |u| u.version)
    }

    /// Takes whatever is queued without waiting: if it holds a version newer
    /// than the last accepted, validates it, copies its parameter vector into
    /// `params` and returns it; otherwise `None` and `params` is untouched.
    /// Invalid samples are counted ([`Self::rejected`]) and never copied.
    pub fn latest(&mut self, params: &mut [f32]) -> Result<Option<WeightsUpdate>, WeightsError> {
        if params.len() != self.params_len {
            return Err(WeightsError::BufferLength { expected: self.params_len, got: params.len() });
        }
        let mut accepted = None;
        // One publisher and a queue of one: normally at most one sample; a
        // reopened service (restarted learner) may briefly hold two.
        while let Some(sample) = self.subscriber.receive().map_err(ipc("receive weights"))? {
            let h = *sample.user_header();
            match validate_weights(&h, sample.payload(), self.run, self.params_len, self.version()) {
                Ok(()) => {
                    params.copy_from_slice(sample.payload());
                    let update = WeightsUpdate {
                        version: h.version,
                        counters: WeightsCounters { updates: h.updates, env_steps: h.env_steps },
                        sent_ns: h.sent_ns,
                    };
                    self.newest = Some(update);
                    accepted = Some(update);
                }
                Err(why) => *self.rejected.entry(why).or_insert(0) += 1,
            }
        }
        Ok(accepted)
    }

    /// Sleeps on the event service until a version newer than `version`
    /// arrives, copies it into `params` and returns it, or returns `None`
    /// once `timeout` has passed. Only versions copied by this call count:
    /// pass the version you hold.
    pub fn wait_newer_than(
        &mut self,
        version: u64,
        timeout: Duration,
        params: &mut [f32],
    ) -> Result<Option<WeightsUpdate>, WeightsError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(update) = self.latest(params)? {
                if update.version > version {
                    return Ok(Some(update));
                }
            }
            if !sleep_until_notified(&self.listener, deadline, "wait for weights")? {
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

    const LEN: usize = 1000;

    fn run_id(name: &str) -> String {
        format!("wtest-{name}-{}", std::process::id())
    }

    fn value(version: u64, i: usize) -> f32 {
        version as f32 + (i % 13) as f32 * 0.25
    }

    fn fill(version: u64) -> impl FnOnce(&mut [f32]) {
        move |p| p.iter_mut().enumerate().for_each(|(i, v)| *v = value(version, i))
    }

    fn counters(version: u64) -> WeightsCounters {
        WeightsCounters { updates: version * 2, env_steps: version * 100 }
    }

    fn exact(params: &[f32], version: u64) -> bool {
        params.iter().enumerate().all(|(i, &v)| v == value(version, i))
    }

    #[test]
    fn one_version_round_trips() {
        let run = run_id("roundtrip");
        let mut tx = WeightsPublisher::create(&run, LEN, 2).unwrap();
        // 2 subscribers × (queue 1 + held 1) + history 1 + loan 1.
        assert_eq!(tx.shared_memory_bytes(), 6 * (LEN * 4 + 56));
        let mut rx = WeightsSubscriber::create(&run, LEN).unwrap();
        let mut params = vec![0.0; LEN];
        assert_eq!(rx.latest(&mut params).unwrap(), None);
        assert_eq!(tx.publish(1, counters(1), fill(1)).unwrap(), 1);
        let got = rx.latest(&mut params).unwrap().expect("version 1");
        assert_eq!((got.version, got.counters), (1, counters(1)));
        assert!(got.sent_ns > 0);
        assert!(exact(&params, 1));
        assert_eq!(rx.version(), 1);
        assert_eq!(rx.latest(&mut params).unwrap(), None, "nothing new");
        assert!(rx.rejected().is_empty());
    }

    #[test]
    fn a_late_subscriber_gets_the_current_version() {
        let run = run_id("late");
        let mut tx = WeightsPublisher::create(&run, LEN, 2).unwrap();
        tx.publish(1, counters(1), fill(1)).unwrap();
        tx.publish(2, counters(2), fill(2)).unwrap();
        let mut rx = WeightsSubscriber::create(&run, LEN).unwrap();
        assert_eq!(tx.serve_new_subscribers().unwrap(), 1);
        let mut params = vec![0.0; LEN];
        let got = rx.wait_newer_than(0, Duration::from_secs(10), &mut params).unwrap().expect("history");
        assert_eq!(got.version, 2);
        assert!(exact(&params, 2));
    }

    #[test]
    fn only_the_newest_of_several_is_returned() {
        let run = run_id("newest");
        let mut tx = WeightsPublisher::create(&run, LEN, 2).unwrap();
        let mut rx = WeightsSubscriber::create(&run, LEN).unwrap();
        for v in 1..=5 {
            tx.publish(v, counters(v), fill(v)).unwrap();
        }
        let mut params = vec![0.0; LEN];
        assert_eq!(rx.latest(&mut params).unwrap().map(|u| u.version), Some(5));
        assert!(exact(&params, 5));
        assert_eq!(rx.latest(&mut params).unwrap(), None);
        assert!(rx.rejected().is_empty(), "overwritten samples are not rejections");
    }

    #[test]
    fn versions_must_grow_at_the_publisher() {
        let run = run_id("grow");
        let mut tx = WeightsPublisher::create(&run, LEN, 1).unwrap();
        assert!(matches!(
            tx.publish(0, counters(0), fill(0)),
            Err(WeightsError::VersionNotNewer { version: 0, last: 0 })
        ));
        tx.publish(3, counters(3), fill(3)).unwrap();
        assert!(matches!(
            tx.publish(3, counters(3), fill(3)),
            Err(WeightsError::VersionNotNewer { version: 3, last: 3 })
        ));
        assert_eq!(tx.version(), 3);
    }

    #[test]
    fn validation_names_what_is_wrong() {
        let h =
            WeightsHeader { magic: WEIGHTS_MAGIC, run: 9, version: 4, param_count: 3, ..Default::default() };
        let mut p = [1.0f32, 2.0, 3.0];
        assert_eq!(validate_weights(&h, &p, 9, 3, 3), Ok(()));
        assert_eq!(validate_weights(&WeightsHeader { magic: 1, ..h }, &p, 9, 3, 3), Err(Reject::Magic));
        assert_eq!(validate_weights(&h, &p, 8, 3, 3), Err(Reject::ForeignRun));
        assert_eq!(validate_weights(&h, &p[..2], 9, 3, 3), Err(Reject::Length));
        assert_eq!(validate_weights(&h, &p, 9, 4, 3), Err(Reject::Length));
        assert_eq!(validate_weights(&h, &p, 9, 3, 4), Err(Reject::StaleVersion));
        p[1] = f32::INFINITY;
        assert_eq!(validate_weights(&h, &p, 9, 3, 3), Err(Reject::NonFinite));
    }

    #[test]
    fn a_foreign_run_or_wrong_length_is_rejected_and_counted() {
        let run = run_id("reject");
        let mut tx = WeightsPublisher::create(&run, LEN, 2).unwrap();
        // Expects another model's parameter count.
        let mut short = WeightsSubscriber::create(&run, LEN - 1).unwrap();
        let mut rx = WeightsSubscriber::create(&run, LEN).unwrap();
        let mut params = vec![7.0; LEN];
        let mut short_params = vec![7.0; LEN - 1];
        tx.publish_with_header(1, counters(1), fill(1), |h| h.run ^= 1).unwrap();
        assert_eq!(rx.latest(&mut params).unwrap(), None);
        assert_eq!(short.latest(&mut short_params).unwrap(), None);
        tx.publish_with_header(2, counters(2), |p| p.fill(f32::NAN), |_| {}).unwrap();
        assert_eq!(rx.latest(&mut params).unwrap(), None);
        assert_eq!(rx.rejected().get(&Reject::ForeignRun), Some(&1));
        assert_eq!(rx.rejected().get(&Reject::NonFinite), Some(&1));
        assert_eq!(short.latest(&mut short_params).unwrap(), None);
        // The run is checked before the length.
        assert_eq!(short.rejected().get(&Reject::ForeignRun), Some(&1));
        assert_eq!(short.rejected().get(&Reject::Length), Some(&1));
        assert!(params.iter().chain(&short_params).all(|&v| v == 7.0), "never copied");
        assert_eq!((rx.version(), short.version()), (0, 0));
        // A valid version after rejected ones is taken.
        tx.publish(3, counters(3), fill(3)).unwrap();
        assert_eq!(rx.latest(&mut params).unwrap().map(|u| u.version), Some(3));
        assert!(matches!(
            rx.latest(&mut short_params),
            Err(WeightsError::BufferLength { expected: LEN, got }) if got == LEN - 1
        ));
    }

    #[test]
    fn wait_newer_than_times_out_cleanly() {
        let run = run_id("timeout");
        let mut tx = WeightsPublisher::create(&run, LEN, 2).unwrap();
        let mut rx = WeightsSubscriber::create(&run, LEN).unwrap();
        let mut params = vec![0.0; LEN];
        let start = Instant::now();
        assert_eq!(rx.wait_newer_than(0, Duration::from_millis(50), &mut params).unwrap(), None);
        assert!(start.elapsed() >= Duration::from_millis(50));
        tx.publish(1, counters(1), fill(1)).unwrap();
        assert_eq!(rx.wait_newer_than(0, Duration::from_secs(10), &mut params).unwrap().unwrap().version, 1);
        // Holding version 1, nothing newer comes.
        assert_eq!(rx.wait_newer_than(1, Duration::from_millis(50), &mut params).unwrap(), None);
        assert!(exact(&params, 1));
    }

    #[test]
    fn a_subscriber_before_the_learner_is_told_to_retry() {
        let run = run_id("early");
        assert!(matches!(WeightsSubscriber::create(&run, LEN), Err(WeightsError::NotPublished { .. })));
        assert!(matches!(WeightsPublisher::create(&run, 0, 1), Err(WeightsError::Zero { .. })));
        assert!(matches!(WeightsPublisher::create("bad/id", LEN, 1), Err(WeightsError::Transport(_))));
    }
}
