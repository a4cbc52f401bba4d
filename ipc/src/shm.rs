//! Messages over iceoryx2 shared memory. Slice messages carry a [`Header`] as the user
//! header and a `[E]` payload written in place in the loaned sample (zero-filled by
//! the loan, then written once by the producer) and read in place by the consumer.
//! Fixed-size messages (poses, stats) are plain `#[repr(C)]` payloads. Service names
//! are `{prefix}/{topic}`.

use crate::messages::{FeaturesHeader, FrameHeader, Header, PoseMessage, StatsMessage};
use crate::transport::{
    IpcError, MessagePublisher, MessageSubscriber, SlicePublisher, SliceSubscriber,
};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use std::collections::VecDeque;
use std::fmt::Debug;
use std::time::Duration;

pub(crate) fn shm<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> IpcError + '_ {
    move |e| IpcError::Shm(format!("{what}: {e:?}"))
}

/// A message kind with its own service.
pub trait Topic {
    /// The service name's last part.
    const TOPIC: &'static str;
}

impl Topic for FrameHeader {
    const TOPIC: &'static str = "frames";
}
impl Topic for FeaturesHeader {
    const TOPIC: &'static str = "features";
}
impl Topic for PoseMessage {
    const TOPIC: &'static str = "poses";
}
impl Topic for StatsMessage {
    const TOPIC: &'static str = "stats";
}

/// A slice service's tuning. Every process opening the service must agree on
/// `subscriber_buffer` and `max_ports` (iceoryx2 refuses larger requirements).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SliceServiceConfig {
    /// Largest payload, elements.
    pub max_len: usize,
    /// Messages each subscriber holds before the oldest is overwritten.
    pub subscriber_buffer: usize,
    /// Publishers and subscribers the service admits.
    pub max_ports: usize,
}

/// The frames service's tuning.
pub type FrameServiceConfig = SliceServiceConfig;

impl Default for SliceServiceConfig {
    fn default() -> Self {
        Self {
            max_len: 640 * 480 * 3,
            subscriber_buffer: 2,
            max_ports: 4,
        }
    }
}

/// A node for a port. iceoryx2 logs at `Error` unless `IOX2_LOG_LEVEL` says otherwise
/// (without a config file it would warn on every start).
pub(crate) fn node() -> Result<Node<ipc::Service>, IpcError> {
    set_log_level_from_env_or(LogLevel::Error);
    NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(shm("node"))
}

fn service_name(prefix: &str, topic: &str) -> Result<ServiceName, IpcError> {
    format!("{prefix}/{topic}")
        .as_str()
        .try_into()
        .map_err(shm("service name"))
}

/// Whether SIGINT or SIGTERM arrived since the last call that said so (the first call
/// installs the handlers: call it once at start). For a loop without a node.
pub fn termination_requested() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

/// A process's own node: on creation it removes what dead nodes (killed processes) left
/// behind, so a restarted stage rejoins; [`ShmNode::wait`] sleeps and tells whether
/// SIGTERM or SIGINT arrived.
pub struct ShmNode {
    node: Node<ipc::Service>,
    /// Dead nodes cleaned up at creation.
    pub cleaned_dead_nodes: u64,
}

impl Debug for ShmNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ShmNode({:?})", self.node.name())
    }
}

impl ShmNode {
    /// Creates the node named `name` and cleans up after dead nodes.
    pub fn create(name: &str) -> Result<Self, IpcError> {
        set_log_level_from_env_or(LogLevel::Error);
        let name: NodeName = name.try_into().map_err(shm("node name"))?;
        let node = NodeBuilder::new()
            .name(&name)
            .create::<ipc::Service>()
            .map_err(shm("node"))?;
        let cleaned_dead_nodes = node.try_cleanup_dead_nodes().cleanups;
        Ok(Self {
            node,
            cleaned_dead_nodes,
        })
    }

    /// Sleeps `cycle`; `false` once termination (SIGTERM, SIGINT) was requested.
    pub fn wait(&self, cycle: Duration) -> bool {
        self.node.wait(cycle).is_ok()
    }
}

type SliceService<H, E> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [E], H>;

fn open_slice<H, E>(
    node: &Node<ipc::Service>,
    prefix: &str,
    cfg: &SliceServiceConfig,
) -> Result<SliceService<H, E>, IpcError>
where
    H: Header + Topic,
    E: Debug + ZeroCopySend + Default + Copy + 'static,
{
    node.service_builder(&service_name(prefix, H::TOPIC)?)
        .publish_subscribe::<[E]>()
        .user_header::<H>()
        .enable_safe_overflow(true)
        .history_size(0)
        .subscriber_max_buffer_size(cfg.subscriber_buffer)
        .subscriber_max_borrowed_samples(cfg.subscriber_buffer)
        .max_publishers(cfg.max_ports)
        .max_subscribers(cfg.max_ports)
        .max_nodes(2 * cfg.max_ports)
        .open_or_create()
        .map_err(shm(H::TOPIC))
}

/// Publishes `H` + `[E]` messages on `{prefix}/{H::TOPIC}`.
pub struct ShmSlicePublisher<H: Header, E: Debug + ZeroCopySend + 'static> {
    _node: Node<ipc::Service>,
    publisher: Publisher<ipc::Service, [E], H>,
    max_len: usize,
}

/// Publishes frames.
pub type ShmFramePublisher = ShmSlicePublisher<FrameHeader, u8>;
/// Publishes features.
pub type ShmFeaturesPublisher = ShmSlicePublisher<FeaturesHeader, f32>;

impl<H: Header, E: Debug + ZeroCopySend + 'static> Debug for ShmSlicePublisher<H, E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ShmSlicePublisher(max_len {})", self.max_len)
    }
}

impl<H, E> ShmSlicePublisher<H, E>
where
    H: Header + Topic,
    E: Debug + ZeroCopySend + Default + Copy + 'static,
{
    /// Creates the node, opens (or creates) the service and a publisher.
    pub fn create(prefix: &str, cfg: SliceServiceConfig) -> Result<Self, IpcError> {
        let node = node()?;
        let service = open_slice::<H, E>(&node, prefix, &cfg)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(cfg.max_len)
            .max_loaned_samples(2)
            .create()
            .map_err(shm("publisher"))?;
        Ok(Self {
            _node: node,
            publisher,
            max_len: cfg.max_len,
        })
    }

    /// Publishes `len` elements under `header` without checking that they agree (what
    /// a rogue or buggy publisher does; for tests of the consumers' checks).
    pub fn publish_unchecked(
        &mut self,
        header: H,
        len: usize,
        fill: &mut dyn FnMut(&mut [E]),
    ) -> Result<(), IpcError> {
        self.send(len, false, &mut |payload| {
            fill(payload);
            Some(header)
        })
        .map(|_| ())
    }

    fn send(
        &mut self,
        len: usize,
        check: bool,
        fill: &mut dyn FnMut(&mut [E]) -> Option<H>,
    ) -> Result<bool, IpcError> {
        IpcError::check_len(len, self.max_len)?;
        let mut sample = self.publisher.loan_slice(len).map_err(shm("loan"))?;
        let Some(header) = fill(sample.payload_mut()) else {
            return Ok(false);
        };
        if check && header.payload_len() != len {
            return Err(IpcError::HeaderMismatch {
                expected: header.payload_len(),
                got: len,
            });
        }
        *sample.user_header_mut() = header;
        sample.send().map_err(shm("send"))?;
        Ok(true)
    }
}

impl<H, E> SlicePublisher<H, E> for ShmSlicePublisher<H, E>
where
    H: Header + Topic,
    E: Debug + ZeroCopySend + Default + Copy + 'static,
{
    fn publish_with(
        &mut self,
        len: usize,
        fill: &mut dyn FnMut(&mut [E]) -> Option<H>,
    ) -> Result<bool, IpcError> {
        self.send(len, true, fill)
    }
}

/// Receives `H` + `[E]` messages from `{prefix}/{H::TOPIC}`. Oldest-first reads keep
/// the received samples borrowed (in place, at most the service's buffer) so the queue
/// depth is known.
pub struct ShmSliceSubscriber<H: Header, E: Debug + ZeroCopySend + 'static> {
    _node: Node<ipc::Service>,
    subscriber: Subscriber<ipc::Service, [E], H>,
    held: VecDeque<Sample<ipc::Service, [E], H>>,
    hold: usize,
    rejected: u64,
}

/// Receives frames.
pub type ShmFrameSubscriber = ShmSliceSubscriber<FrameHeader, u8>;
/// Receives features.
pub type ShmFeaturesSubscriber = ShmSliceSubscriber<FeaturesHeader, f32>;

impl<H: Header, E: Debug + ZeroCopySend + 'static> Debug for ShmSliceSubscriber<H, E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ShmSliceSubscriber(held {})", self.held.len())
    }
}

impl<H, E> ShmSliceSubscriber<H, E>
where
    H: Header + Topic,
    E: Debug + ZeroCopySend + Default + Copy + 'static,
{
    /// Creates the node, opens (or creates) the service and a subscriber.
    pub fn create(prefix: &str, cfg: SliceServiceConfig) -> Result<Self, IpcError> {
        let node = node()?;
        let service = open_slice::<H, E>(&node, prefix, &cfg)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(cfg.subscriber_buffer)
            .create()
            .map_err(shm("subscriber"))?;
        Ok(Self {
            _node: node,
            subscriber,
            held: VecDeque::with_capacity(cfg.subscriber_buffer),
            hold: cfg.subscriber_buffer.max(1),
            rejected: 0,
        })
    }

    /// Messages received and waiting for [`SliceSubscriber::next`] (after a call).
    pub fn queue_depth(&self) -> usize {
        self.held.len()
    }

    fn valid(&mut self, sample: &Sample<ipc::Service, [E], H>) -> bool {
        let ok = sample
            .user_header()
            .validate(sample.payload().len())
            .is_ok();
        if !ok {
            self.rejected += 1;
        }
        ok
    }
}

impl<H, E> SliceSubscriber<H, E> for ShmSliceSubscriber<H, E>
where
    H: Header + Topic,
    E: Debug + ZeroCopySend + Default + Copy + 'static,
{
    fn newest(&mut self, read: &mut dyn FnMut(&H, &[E])) -> Result<Option<usize>, IpcError> {
        let mut latest = None;
        let mut received = 0usize;
        while let Some(sample) = self.held.pop_front() {
            received += 1;
            latest = Some(sample);
        }
        while let Some(sample) = self.subscriber.receive().map_err(shm("receive"))? {
            received += 1;
            if self.valid(&sample) {
                latest = Some(sample);
            }
        }
        let Some(sample) = latest else {
            return Ok(None);
        };
        read(sample.user_header(), sample.payload());
        Ok(Some(received - 1))
    }

    fn next(&mut self, read: &mut dyn FnMut(&H, &[E])) -> Result<bool, IpcError> {
        while self.held.len() < self.hold {
            let Some(sample) = self.subscriber.receive().map_err(shm("receive"))? else {
                break;
            };
            if self.valid(&sample) {
                self.held.push_back(sample);
            }
        }
        let Some(sample) = self.held.pop_front() else {
            return Ok(false);
        };
        read(sample.user_header(), sample.payload());
        Ok(true)
    }

    fn rejected(&self) -> u64 {
        self.rejected
    }
}

type MessageService<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;

fn open_message<T>(node: &Node<ipc::Service>, prefix: &str) -> Result<MessageService<T>, IpcError>
where
    T: Topic + Debug + ZeroCopySend + Copy + 'static,
{
    node.service_builder(&service_name(prefix, T::TOPIC)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .history_size(0)
        .subscriber_max_buffer_size(16)
        .max_publishers(8)
        .max_subscribers(8)
        .max_nodes(16)
        .open_or_create()
        .map_err(shm(T::TOPIC))
}

/// Publishes fixed-size messages on `{prefix}/{T::TOPIC}`.
pub struct ShmMessagePublisher<T: Debug + ZeroCopySend + 'static> {
    _node: Node<ipc::Service>,
    publisher: Publisher<ipc::Service, T, ()>,
}

impl<T: Debug + ZeroCopySend + 'static> Debug for ShmMessagePublisher<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ShmMessagePublisher")
    }
}

impl<T: Topic + Debug + ZeroCopySend + Copy + 'static> ShmMessagePublisher<T> {
    /// Creates the node, opens (or creates) the service and a publisher.
    pub fn create(prefix: &str) -> Result<Self, IpcError> {
        let node = node()?;
        let publisher = open_message::<T>(&node, prefix)?
            .publisher_builder()
            .create()
            .map_err(shm("publisher"))?;
        Ok(Self {
            _node: node,
            publisher,
        })
    }
}

impl<T: Topic + Debug + ZeroCopySend + Copy + 'static> MessagePublisher<T>
    for ShmMessagePublisher<T>
{
    fn send(&mut self, message: &T) -> Result<(), IpcError> {
        self.publisher
            .send_copy(*message)
            .map_err(shm("send"))
            .map(|_| ())
    }
}

/// Receives fixed-size messages from `{prefix}/{T::TOPIC}` (16 held, oldest dropped).
pub struct ShmMessageSubscriber<T: Debug + ZeroCopySend + 'static> {
    _node: Node<ipc::Service>,
    subscriber: Subscriber<ipc::Service, T, ()>,
}

impl<T: Debug + ZeroCopySend + 'static> Debug for ShmMessageSubscriber<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ShmMessageSubscriber")
    }
}

impl<T: Topic + Debug + ZeroCopySend + Copy + 'static> ShmMessageSubscriber<T> {
    /// Creates the node, opens (or creates) the service and a subscriber.
    pub fn create(prefix: &str) -> Result<Self, IpcError> {
        let node = node()?;
        let subscriber = open_message::<T>(&node, prefix)?
            .subscriber_builder()
            .buffer_size(16)
            .create()
            .map_err(shm("subscriber"))?;
        Ok(Self {
            _node: node,
            subscriber,
        })
    }
}

impl<T: Topic + Debug + ZeroCopySend + Copy + 'static> MessageSubscriber<T>
    for ShmMessageSubscriber<T>
{
    fn drain(&mut self, read: &mut dyn FnMut(&T)) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(sample) = self.subscriber.receive().map_err(shm("receive"))? {
            read(sample.payload());
            n += 1;
        }
        Ok(n)
    }
}
