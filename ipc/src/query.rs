//! Queries to a live backend over iceoryx2 request/response on `{prefix}/query`: the
//! request and the response are byte slices (UTF-8 JSON by convention), so the
//! protocol can grow without new wire types. The server answers between frames
//! ([`QueryServer::serve`] never blocks); the client waits for its answer up to a
//! deadline. Requests and responses are at most [`MAX_MESSAGE`] bytes (segments of a
//! fixed size: a response that outgrows its segment would not reach the client).

use crate::shm::{node, shm};
use crate::transport::IpcError;
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// Largest request or response, bytes.
pub const MAX_MESSAGE: usize = 1 << 20;

type QueryService = iceoryx2::service::port_factory::request_response::PortFactory<
    ipc::Service,
    [u8],
    (),
    [u8],
    (),
>;

fn open(node: &Node<ipc::Service>, prefix: &str) -> Result<QueryService, IpcError> {
    let name: ServiceName = format!("{prefix}/query")
        .as_str()
        .try_into()
        .map_err(shm("service name"))?;
    node.service_builder(&name)
        .request_response::<[u8], [u8]>()
        .max_clients(8)
        .max_servers(1)
        .open_or_create()
        .map_err(shm("query service"))
}

/// Answers queries on `{prefix}/query`.
pub struct QueryServer {
    _node: Node<ipc::Service>,
    server: Server<ipc::Service, [u8], (), [u8], ()>,
}

impl std::fmt::Debug for QueryServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "QueryServer")
    }
}

impl QueryServer {
    /// Creates the node, the service and the server.
    pub fn create(prefix: &str) -> Result<Self, IpcError> {
        let node = node()?;
        let service = open(&node, prefix)?;
        let server = service
            .server_builder()
            .initial_max_slice_len(MAX_MESSAGE)
            .create()
            .map_err(shm("server"))?;
        Ok(Self {
            _node: node,
            server,
        })
    }

    /// Answers every request waiting now with `answer(request)`; returns how many.
    pub fn serve(&mut self, answer: &mut dyn FnMut(&[u8]) -> Vec<u8>) -> Result<usize, IpcError> {
        self.server
            .update_connections()
            .map_err(shm("server connections"))?;
        let mut served = 0;
        while let Some(request) = self.server.receive().map_err(shm("receive"))? {
            let mut reply = answer(request.payload());
            if reply.len() > MAX_MESSAGE {
                reply = format!(
                    "{{\"error\": \"answer of {} bytes exceeds the {MAX_MESSAGE}-byte limit\"}}",
                    reply.len()
                )
                .into_bytes();
            }
            let response = request
                .loan_slice_uninit(reply.len())
                .map_err(shm("loan response"))?;
            response
                .write_from_slice(&reply)
                .send()
                .map_err(shm("send response"))?;
            served += 1;
        }
        Ok(served)
    }
}

/// Sends queries to `{prefix}/query`.
pub struct QueryClient {
    _node: Node<ipc::Service>,
    client: Client<ipc::Service, [u8], (), [u8], ()>,
}

impl std::fmt::Debug for QueryClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "QueryClient")
    }
}

impl QueryClient {
    /// Creates the node, opens (or creates) the service and a client.
    pub fn create(prefix: &str) -> Result<Self, IpcError> {
        let node = node()?;
        let service = open(&node, prefix)?;
        let client = service
            .client_builder()
            .initial_max_slice_len(MAX_MESSAGE)
            .create()
            .map_err(shm("client"))?;
        Ok(Self {
            _node: node,
            client,
        })
    }

    /// Sends `request` and waits up to `timeout` for the answer; `Ok(None)` when none
    /// came (no server, or it is busy).
    pub fn ask(&mut self, request: &[u8], timeout: Duration) -> Result<Option<Vec<u8>>, IpcError> {
        IpcError::check_len(request.len(), MAX_MESSAGE)?;
        self.client
            .update_connections()
            .map_err(shm("client connections"))?;
        let pending = self
            .client
            .loan_slice_uninit(request.len())
            .map_err(shm("loan request"))?
            .write_from_slice(request)
            .send()
            .map_err(shm("send request"))?;
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(response) = pending.receive().map_err(shm("receive response"))? {
                return Ok(Some(response.payload().to_vec()));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_request_gets_its_answer() {
        let prefix = format!("rvipe-test-query-{}", std::process::id());
        let (ready, wait) = std::sync::mpsc::channel();
        let name = prefix.clone();
        let handle = std::thread::spawn(move || {
            let mut server = QueryServer::create(&name).unwrap();
            ready.send(()).unwrap();
            let mut served = 0;
            let start = Instant::now();
            while served < 2 && start.elapsed() < Duration::from_secs(10) {
                served += server
                    .serve(&mut |req| {
                        let mut r = b"echo:".to_vec();
                        r.extend_from_slice(req);
                        r
                    })
                    .unwrap();
                std::thread::sleep(Duration::from_millis(1));
            }
            served
        });
        wait.recv().unwrap();
        let mut client = QueryClient::create(&prefix).unwrap();
        let big = vec![b'x'; 10_000];
        let a = client
            .ask(b"chair", Duration::from_secs(5))
            .unwrap()
            .unwrap();
        assert_eq!(a, b"echo:chair");
        let b = client.ask(&big, Duration::from_secs(5)).unwrap().unwrap();
        assert_eq!(b.len(), 10_005);
        assert!(
            client
                .ask(&vec![0; MAX_MESSAGE + 1], Duration::from_millis(10))
                .is_err()
        );
        assert_eq!(handle.join().unwrap(), 2);
    }

    #[test]
    fn no_server_means_no_answer_not_a_hang() {
        let prefix = format!("rvipe-test-noserver-{}", std::process::id());
        let mut client = QueryClient::create(&prefix).unwrap();
        let t = Instant::now();
        assert_eq!(
            client.ask(b"chair", Duration::from_millis(200)).unwrap(),
            None
        );
        assert!(t.elapsed() < Duration::from_secs(5));
    }
}
