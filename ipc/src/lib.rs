//! Wire types and transports between the capture, inference and backend processes:
//! `#[repr(C)]` zero-copy messages over iceoryx2 ([`shm`]), and an in-process twin with
//! the same interface ([`local`]) for single-process runs and tests.
//!
//! ```
//! use rvipe_ipc::{FrameHeader, SlicePublisher, SliceSubscriber, local, pixel_format};
//!
//! let (mut tx, mut rx) = local::channel(4 * 2 * 3, 2);
//! let header = FrameHeader { seq: 7, width: 4, height: 2, stride: 12, pixel_format: pixel_format::RGB8, ..Default::default() };
//! tx.publish(header, &mut |pixels| pixels.fill(9)).unwrap();
//! let mut seen = 0;
//! rx.newest(&mut |h, pixels| seen = h.seq + pixels.iter().map(|&p| p as u64).sum::<u64>()).unwrap();
//! assert_eq!(seen, 7 + 9 * 24);
//! ```

pub mod clock;
pub mod error;
pub mod local;
pub mod messages;
pub mod query;
pub mod shm;
pub mod transport;

pub use messages::{
    FeaturesHeader, FrameHeader, Header, PoseMessage, StatsMessage, feature_source, feature_status,
    pixel_format, tracking_state,
};
pub use transport::{
    FeaturesPublisher, FeaturesSubscriber, FramePublisher, FrameSubscriber, IpcError,
    MessagePublisher, MessageSubscriber, SlicePublisher, SliceSubscriber,
};
