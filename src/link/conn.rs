//! A blocking connection to the UMAC with exactly one request in flight, on
//! buffers allocated once. A request may outlive a cycle's deadline: it
//! stays in flight and the next wait continues it, so a late reply is never
//! taken for the answer to a newer request.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

use pmac_protocol::{Completed, Exchange, Request, Step, MAX_REPLY_LEN, MAX_REQUEST_LEN};

use super::LinkError;

/// Longest text reply accepted (several continuation packets).
pub const REPLY_CAPACITY: usize = 16 * 1024;

/// Where a request stands after a wait.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// The reply is complete; its bytes are in [`Connection::reply`].
    Complete(Completed),
    /// The deadline passed first; the request is still in flight.
    Pending,
}

/// One TCP connection to the controller.
#[derive(Debug)]
pub struct Connection {
    stream: TcpStream,
    peer: SocketAddr,
    packet: [u8; MAX_REQUEST_LEN],
    read_buf: Box<[u8; MAX_REPLY_LEN]>,
    reply: Vec<u8>,
    in_flight: Option<Exchange>,
}

impl Connection {
    /// Connects within `timeout`, with Nagle off.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self, LinkError> {
        let stream = TcpStream::connect_timeout(&addr, timeout).map_err(|source| {
            if source.kind() == ErrorKind::TimedOut || source.kind() == ErrorKind::WouldBlock {
                LinkError::ConnectTimeout { addr, timeout }
            } else {
                LinkError::Connect { addr, source }
            }
        })?;
        stream.set_nodelay(true).map_err(|source| LinkError::Io {
            action: "set TCP_NODELAY",
            source,
        })?;
        Ok(Self {
            stream,
            peer: addr,
            packet: [0; MAX_REQUEST_LEN],
            read_buf: Box::new([0; MAX_REPLY_LEN]),
            reply: Vec::with_capacity(REPLY_CAPACITY),
            in_flight: None,
        })
    }

    pub fn peer(&self) -> SocketAddr {
        self.peer
    }

    /// Whether a request is waiting for its reply.
    pub fn in_flight(&self) -> bool {
        self.in_flight.is_some()
    }

    /// The bytes of the last completed reply.
    pub fn reply(&self) -> &[u8] {
        &self.reply
    }

    /// Sends a request. Refused while another is in flight.
    pub fn begin<D: AsRef<[u8]>>(&mut self, request: &Request<D>) -> Result<(), LinkError> {
        if let Some(busy) = &self.in_flight {
            return Err(LinkError::Busy {
                in_flight: busy.request().to_string(),
            });
        }
        self.reply.clear();
        let (exchange, len) = Exchange::start(request, &mut self.packet)
            .map_err(|e| LinkError::Protocol(e.to_string()))?;
        self.stream
            .write_all(&self.packet[..len])
            .map_err(|source| LinkError::Io {
                action: "send a request",
                source,
            })?;
        self.in_flight = Some(exchange);
        Ok(())
    }

    /// Reads until the reply in flight completes or `deadline` passes.
    pub fn wait(&mut self, deadline: Instant) -> Result<Progress, LinkError> {
        loop {
            let Some(exchange) = self.in_flight.as_mut() else {
                return Err(LinkError::Protocol("no request in flight".into()));
            };
            if !readable_by(&self.stream, deadline)? {
                return Ok(Progress::Pending);
            }
            let n = match self.stream.read(&mut self.read_buf[..]) {
                Ok(0) => {
                    return Err(LinkError::Closed {
                        request: exchange.request().to_string(),
                        received: exchange.received(),
                    })
                }
                Ok(n) => n,
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Ok(Progress::Pending)
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(source) => {
                    return Err(LinkError::Io {
                        action: "read a reply",
                        source,
                    })
                }
            };
            match exchange.feed(&self.read_buf[..n], &mut self.reply) {
                Ok(Step::NeedMore) => {}
                Ok(Step::Send(continuation)) => {
                    self.stream
                        .write_all(&continuation)
                        .map_err(|source| LinkError::Io {
                            action: "send READREADY / GETBUFFER to continue a reply",
                            source,
                        })?
                }
                Ok(Step::Complete(done)) => {
                    self.in_flight = None;
                    return Ok(Progress::Complete(done));
                }
                Err(e) => {
                    self.in_flight = None;
                    return Err(LinkError::Protocol(e.to_string()));
                }
            }
        }
    }

    /// The request in flight gave up on: its exchange is forgotten (for a
    /// reply that will not complete: a short packet whose READREADY says
    /// nothing more is waiting). Returns whether one was in flight.
    ///
    /// A READREADY the exchange sent is still answered: its bytes are read
    /// (until `deadline`) before the exchange is dropped, so they cannot be
    /// taken for the next request's reply; `Ok(false)` if they did not all
    /// come by then (the request stays in flight).
    pub fn abandon(&mut self, deadline: Instant) -> Result<bool, LinkError> {
        let due = self.in_flight.as_ref().and_then(Exchange::read_ready_due);
        if let Some(mut due) = due {
            let mut scratch = [0u8; 2];
            while due > 0 {
                if !readable_by(&self.stream, deadline)? {
                    return Ok(false);
                }
                match self.stream.read(&mut scratch[..due]) {
                    Ok(0) => {
                        return Err(LinkError::Closed {
                            request: "READREADY".into(),
                            received: 2 - due,
                        })
                    }
                    Ok(n) => due -= n,
                    Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                        return Ok(false)
                    }
                    Err(e) if e.kind() == ErrorKind::Interrupted => {}
                    Err(source) => {
                        return Err(LinkError::Io {
                            action: "read a reply",
                            source,
                        })
                    }
                }
            }
        }
        self.in_flight = None;
        Ok(true)
    }

    /// The exchange in flight, if any (e.g. to see how its reply stands).
    pub fn exchange(&self) -> Option<&Exchange> {
        self.in_flight.as_ref()
    }

    /// Sends `request` and returns the bytes of the one read that answers
    /// it, unframed (for a reply whose framing is not known, e.g. text
    /// under another client's I3). Set-up only: allocates nothing but is
    /// not for the cycle.
    pub fn raw_packet<D: AsRef<[u8]>>(
        &mut self,
        request: &Request<D>,
        timeout: Duration,
    ) -> Result<&[u8], LinkError> {
        if let Some(busy) = &self.in_flight {
            return Err(LinkError::Busy {
                in_flight: busy.request().to_string(),
            });
        }
        let len = request
            .encode_into(&mut self.packet)
            .map_err(|e| LinkError::Protocol(e.to_string()))?;
        self.stream
            .write_all(&self.packet[..len])
            .map_err(|source| LinkError::Io {
                action: "send a request",
                source,
            })?;
        self.stream
            .set_read_timeout(Some(timeout.max(Duration::from_micros(1))))
            .map_err(|source| LinkError::Io {
                action: "set the read timeout",
                source,
            })?;
        let n = loop {
            match self.stream.read(&mut self.read_buf[..]) {
                Ok(0) => {
                    return Err(LinkError::Closed {
                        request: request.code().to_string(),
                        received: 0,
                    })
                }
                Ok(n) => break n,
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Err(LinkError::Timeout {
                        request: request.code().to_string(),
                        waited: timeout,
                    })
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(source) => {
                    return Err(LinkError::Io {
                        action: "read a reply",
                        source,
                    })
                }
            }
        };
        self.reply.clear();
        self.reply.extend_from_slice(&self.read_buf[..n]);
        Ok(&self.reply)
    }

    /// Sends a request and waits up to `timeout` for its reply. A timeout
    /// is an error: the caller must drop the connection (a late reply would
    /// otherwise be read as the next request's).
    pub fn transact<D: AsRef<[u8]>>(
        &mut self,
        request: &Request<D>,
        timeout: Duration,
    ) -> Result<Completed, LinkError> {
        self.begin(request)?;
        match self.wait(Instant::now() + timeout)? {
            Progress::Complete(done) => Ok(done),
            Progress::Pending => Err(LinkError::Timeout {
                request: request.code().to_string(),
                waited: timeout,
            }),
        }
    }

    /// GETRESPONSE `command`; the reply's lines on success, the controller's
    /// ERRnnn as an error. For set-up and operator commands, not the cycle.
    pub fn command(&mut self, command: &str, timeout: Duration) -> Result<String, LinkError> {
        let request = Request::get_response(command.as_bytes())
            .map_err(|e| LinkError::Protocol(format!("{command:?}: {e}")))?;
        let done = self.transact(&request, timeout)?;
        let text = done
            .text(&self.reply)
            .ok_or_else(|| LinkError::UnexpectedReply {
                request: command.to_string(),
                detail: "not a text reply".into(),
            })?;
        if let Some(error) = text.error() {
            return Err(LinkError::Controller {
                command: command.to_string(),
                error: error.to_string(),
            });
        }
        if text.status() == pmac_protocol::TextStatus::Busy {
            return Err(LinkError::UnexpectedReply {
                request: command.to_string(),
                detail: "the controller answered busy (NUL)".into(),
            });
        }
        let lines: Vec<String> = text
            .lines()
            .map(|l| String::from_utf8_lossy(l).into_owned())
            .collect();
        Ok(lines.join("\n"))
    }

    /// [`Self::command`] for a query of one integer (an I-variable): its
    /// reply as an integer in `range`, else `UnexpectedReply` naming the
    /// request and saying the reply is not `what`.
    pub fn query_integer(
        &mut self,
        command: &str,
        range: std::ops::RangeInclusive<u32>,
        what: &str,
        timeout: Duration,
    ) -> Result<u32, LinkError> {
        let text = self.command(command, timeout)?;
        let (low, high) = (f64::from(*range.start()), f64::from(*range.end()));
        pmac_protocol::ascii::parse_number(text.trim().as_bytes())
            .ok()
            .map(|n| n.as_f64())
            .filter(|v| v.is_finite() && (low..=high).contains(v) && v.fract() == 0.0)
            .map(|v| v as u32)
            .ok_or_else(|| LinkError::UnexpectedReply {
                request: command.into(),
                detail: format!("{text:?} is not {what}"),
            })
    }
}

/// Waits until `stream` has bytes to read (or its peer closed it) or
/// `deadline` passes; `Ok(false)` at the deadline. The cycle waits this
/// way, not by the socket's read timeout: Linux rounds SO_RCVTIMEO up to
/// the kernel's tick, so a 600 µs timeout blocked about 8 ms and every
/// missed deadline held the loop off (docs/faults.md, the realtime Turbo
/// table); ppoll's timeout is an hrtimer's. A read after `true` does not
/// block.
fn readable_by(stream: &TcpStream, deadline: Instant) -> Result<bool, LinkError> {
    loop {
        let now = Instant::now();
        if now >= deadline {
            return Ok(false);
        }
        let left = deadline - now;
        let timeout = libc::timespec {
            tv_sec: left.as_secs() as libc::time_t,
            tv_nsec: left.subsec_nanos() as _,
        };
        let mut fd = libc::pollfd {
            fd: stream.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd for a socket `stream` owns, a valid
        // timespec, no signal mask.
        let rc = unsafe { libc::ppoll(&mut fd, 1, &timeout, std::ptr::null()) };
        if rc > 0 {
            return Ok(true);
        }
        if rc == 0 {
            return Ok(false);
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != ErrorKind::Interrupted {
            return Err(LinkError::Io {
                action: "wait for a reply",
                source: e,
            });
        }
    }
}
