//! Shared helpers of the integration tests: start a simulator on port 0 and
//! talk to it through pmac-protocol's client codec over real TCP.
#![allow(dead_code)]

use bytes::Bytes;
use futures::{SinkExt, StreamExt};
use pmac_protocol::{ClientCodec, ClientEvent, Continuation, Reply, Request};
use sim_umac::{SimConfig, SimHandle, TimingMode};
use std::time::Duration;
use tokio::net::TcpStream;
use tokio_util::codec::Framed;

/// A simulator on an ephemeral port.
pub fn start(timing: TimingMode) -> SimHandle {
    start_with(timing, |_| {})
}

/// A simulator on an ephemeral port, configuration adjusted by `adjust`.
pub fn start_with(timing: TimingMode, adjust: impl FnOnce(&mut SimConfig)) -> SimHandle {
    let mut config = SimConfig::default();
    config.file.server.listen = "127.0.0.1:0".parse().unwrap();
    config.file.timing.mode = timing;
    adjust(&mut config);
    sim_umac::spawn(config).expect("sim-umac starts")
}

/// A PMAC Ethernet client over pmac-protocol's codec.
pub struct Client {
    framed: Framed<TcpStream, ClientCodec>,
    /// GETBUFFER continuations sent so far.
    pub continuations: usize,
}

impl Client {
    /// Connect to `sim`.
    pub async fn connect(sim: &SimHandle) -> Self {
        let stream = TcpStream::connect(sim.local_addr()).await.expect("connect");
        stream.set_nodelay(true).unwrap();
        Self {
            framed: Framed::new(stream, ClientCodec::new()),
            continuations: 0,
        }
    }

    /// Connect and run the usual handshake.
    pub async fn handshake(sim: &SimHandle) -> Self {
        let mut c = Self::connect(sim).await;
        assert_eq!(c.command("i6=1 i3=2").await, "\u{6}");
        c
    }

    /// One request and its complete reply (continuations included).
    pub async fn request(&mut self, request: Request) -> Reply {
        self.try_request(request, Duration::from_secs(10))
            .await
            .expect("a reply in time")
    }

    /// One request; `None` if no complete reply arrives within `timeout`.
    pub async fn try_request(&mut self, request: Request, timeout: Duration) -> Option<Reply> {
        self.framed.send(request).await.expect("send");
        loop {
            let event = tokio::time::timeout(timeout, self.framed.next())
                .await
                .ok()?;
            match event
                .expect("connection open")
                .expect("a well-formed reply")
            {
                ClientEvent::Reply(reply) => return Some(reply),
                ClientEvent::ContinuationNeeded => {
                    self.continuations += 1;
                    self.framed
                        .send(Continuation)
                        .await
                        .expect("send continuation");
                }
            }
        }
    }

    /// A GETRESPONSE command and its reply text, framing included.
    pub async fn command(&mut self, text: &str) -> String {
        let request = Request::get_response(Bytes::copy_from_slice(text.as_bytes())).unwrap();
        match self.request(request).await {
            Reply::Text(bytes) => String::from_utf8(bytes.to_vec()).expect("ASCII reply"),
            other => panic!("{text}: expected text, got {other:?}"),
        }
    }

    /// The reply lines of a command that must succeed.
    pub async fn lines(&mut self, text: &str) -> Vec<String> {
        let reply = self.command(text).await;
        let body = reply
            .strip_suffix('\u{6}')
            .unwrap_or_else(|| panic!("{text}: no ACK in {reply:?}"));
        body.split_terminator('\r').map(str::to_string).collect()
    }

    /// One numeric value.
    pub async fn value(&mut self, text: &str) -> f64 {
        let lines = self.lines(text).await;
        assert_eq!(lines.len(), 1, "{text}: {lines:?}");
        lines[0]
            .parse()
            .unwrap_or_else(|_| panic!("{text}: not a number: {lines:?}"))
    }
}
