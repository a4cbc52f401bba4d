//! Frames over iceoryx2 shared memory: a `[u8]` payload with a [`FrameHeader`] user
//! header, written in place in the loaned sample (zero-filled by the loan, then the
//! pixels are written once by the producer) and read in place by the consumer.

use crate::messages::FrameHeader;
use crate::transport::{FramePublisher, FrameSubscriber, IpcError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

pub(crate) fn shm<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> IpcError + '_ {
    move |e| IpcError::Shm(format!("{what}: {e:?}"))
}

/// Frames service tuning.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameServiceConfig {
    /// Largest frame, bytes.
    pub max_len: usize,
    /// Frames each subscriber holds before the oldest is overwritten.
    pub subscriber_buffer: usize,
    /// Publishers and subscribers the service admits.
    pub max_ports: usize,
}

impl Default for FrameServiceConfig {
    fn default() -> Self {
        Self {
            max_len: 640 * 480 * 3,
            subscriber_buffer: 2,
            max_ports: 4,
        }
    }
}

type FrameService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [u8],
    FrameHeader,
>;

/// The node of a port. iceoryx2 logs at `Error` unless `IOX2_LOG_LEVEL` says otherwise
/// (without a config file it would warn on every start).
pub(crate) fn node() -> Result<Node<ipc::Service>, IpcError> {
    set_log_level_from_env_or(LogLevel::Error);
    NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(shm("node"))
}

fn open(
    node: &Node<ipc::Service>,
    prefix: &str,
    cfg: &FrameServiceConfig,
) -> Result<FrameService, IpcError> {
    let name: ServiceName = format!("{prefix}/frames")
        .as_str()
        .try_into()
        .map_err(shm("service name"))?;
    node.service_builder(&name)
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeader>()
        .enable_safe_overflow(true)
        .history_size(0)
        .subscriber_max_buffer_size(cfg.subscriber_buffer)
        .max_publishers(cfg.max_ports)
        .max_subscribers(cfg.max_ports)
        .open_or_create()
        .map_err(shm("frames service"))
}

/// Publishes frames on `{prefix}/frames`.
pub struct ShmFramePublisher {
    _node: Node<ipc::Service>,
    publisher: Publisher<ipc::Service, [u8], FrameHeader>,
    max_len: usize,
}

impl std::fmt::Debug for ShmFramePublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ShmFramePublisher(max_len {})", self.max_len)
    }
}

impl ShmFramePublisher {
    /// Creates the node, opens (or creates) the service and a publisher.
    pub fn create(prefix: &str, cfg: FrameServiceConfig) -> Result<Self, IpcError> {
        let node = node()?;
        let service = open(&node, prefix, &cfg)?;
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
}

impl FramePublisher for ShmFramePublisher {
    fn publish(
        &mut self,
        header: FrameHeader,
        fill: &mut dyn FnMut(&mut [u8]),
    ) -> Result<(), IpcError> {
        let len = header.payload_len();
        IpcError::check_len(len, self.max_len)?;
        let mut sample = self.publisher.loan_slice(len).map_err(shm("loan"))?;
        *sample.user_header_mut() = header;
        fill(sample.payload_mut());
        sample.send().map_err(shm("send"))?;
        Ok(())
    }
}

/// Receives frames from `{prefix}/frames`.
pub struct ShmFrameSubscriber {
    _node: Node<ipc::Service>,
    subscriber: Subscriber<ipc::Service, [u8], FrameHeader>,
}

impl std::fmt::Debug for ShmFrameSubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ShmFrameSubscriber")
    }
}

impl ShmFrameSubscriber {
    /// Creates the node, opens (or creates) the service and a subscriber.
    pub fn create(prefix: &str, cfg: FrameServiceConfig) -> Result<Self, IpcError> {
        let node = node()?;
        let service = open(&node, prefix, &cfg)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(cfg.subscriber_buffer)
            .create()
            .map_err(shm("subscriber"))?;
        Ok(Self {
            _node: node,
            subscriber,
        })
    }
}

impl FrameSubscriber for ShmFrameSubscriber {
    fn newest(
        &mut self,
        read: &mut dyn FnMut(&FrameHeader, &[u8]),
    ) -> Result<Option<usize>, IpcError> {
        let mut latest = None;
        let mut received = 0usize;
        while let Some(sample) = self.subscriber.receive().map_err(shm("receive"))? {
            received += 1;
            latest = Some(sample);
        }
        let Some(sample) = latest else {
            return Ok(None);
        };
        let header = *sample.user_header();
        let payload = sample.payload();
        if payload.len() != header.payload_len() {
            return Err(IpcError::HeaderMismatch {
                expected: header.payload_len(),
                got: payload.len(),
            });
        }
        read(&header, payload);
        Ok(Some(received - 1))
    }
}
