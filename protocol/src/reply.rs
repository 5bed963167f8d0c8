//! Reply packets, one variant per reply kind, their byte-exact encoding for
//! servers, and the chunking of long text into GETBUFFER continuation packets.

use bytes::{BufMut, Bytes};
use thiserror::Error;

use crate::error_code::PmacError;
use crate::packet::{RequestCode, MAX_REPLY_LEN};

/// The byte real controllers answer FLUSH with (`'@'`).
pub const FLUSH_ACK: u8 = 0x40;

/// The two bytes of a READREADY reply; the first is non-zero when text waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ReadReady(pub [u8; 2]);

impl ReadReady {
    /// The reply a server sends: `[1, 0]` when text is waiting, `[0, 0]` if not.
    pub fn new(text_waiting: bool) -> Self {
        Self([u8::from(text_waiting), 0])
    }

    /// Whether text is waiting to be fetched with GETBUFFER.
    pub fn text_waiting(&self) -> bool {
        self.0[0] != 0
    }
}

/// The 4-byte WRITEBUFFER status: byte 3 = 0x80 on error, byte 2 = error
/// number, bytes 1..0 = line number (byte 0 least significant).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct WriteBufferStatus {
    /// The error, if the download failed.
    pub error: Option<PmacError>,
    /// The line number the status refers to.
    pub line: u16,
}

/// Flag in byte 3 of a WRITEBUFFER status that marks an error.
const WRITE_BUFFER_ERROR_FLAG: u8 = 0x80;

impl WriteBufferStatus {
    /// Read the status from its 4 bytes. Without the error flag, byte 2 is ignored.
    pub fn from_bytes(bytes: [u8; 4]) -> Self {
        let error = (bytes[3] & WRITE_BUFFER_ERROR_FLAG != 0)
            .then(|| PmacError::from_number(bytes[2].into()));
        Self {
            error,
            line: u16::from_le_bytes([bytes[0], bytes[1]]),
        }
    }

    /// The 4 wire bytes; `None` if the error number does not fit in a byte.
    pub fn to_bytes(&self) -> Option<[u8; 4]> {
        let [lo, hi] = self.line.to_le_bytes();
        match self.error {
            None => Some([lo, hi, 0, 0]),
            Some(error) => {
                let number = u8::try_from(error.number()).ok()?;
                Some([lo, hi, number, WRITE_BUFFER_ERROR_FLAG])
            }
        }
    }
}

/// One reply packet, as a server sends it and as a client receives it.
///
/// On the client side `Text` holds the whole reply, continuation packets
/// concatenated; on the server side each `Text` is one packet of at most
/// 1400 bytes (see [`PendingText`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// GETRESPONSE / GETBUFFER text, framing included (see [`crate::text`]).
    Text(Bytes),
    /// The one-byte ack of SENDLINE, FLUSH, SETMEM, SETBIT, SETBITS and PORT
    /// (PORT read: the port's value).
    Byte(u8),
    /// GETMEM: the raw bytes.
    Memory(Bytes),
    /// READREADY.
    ReadReady(ReadReady),
    /// WRITEBUFFER.
    WriteBuffer(WriteBufferStatus),
    /// IPADDRESS: the controller's address.
    IpAddress([u8; 4]),
    /// CTRL_RESPONSE: raw text, no terminator.
    Control(Bytes),
}

/// A reply that cannot be sent as one packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ReplyEncodeError {
    /// Longer than one reply packet; text must be chunked with [`PendingText`].
    #[error("{kind} reply of {len} bytes exceeds the 1400-byte reply packet")]
    TooLong {
        /// Which reply.
        kind: &'static str,
        /// Its length.
        len: usize,
    },
    /// A WRITEBUFFER error number above 255 has no wire form.
    #[error("WRITEBUFFER error number {number} does not fit in the status byte")]
    ErrorNumberTooLarge {
        /// The number.
        number: u16,
    },
}

impl Reply {
    /// A short name of the reply kind, for error messages.
    pub fn kind_name(&self) -> &'static str {
        match self {
            Self::Text(_) => "text",
            Self::Byte(_) => "one-byte",
            Self::Memory(_) => "GETMEM",
            Self::ReadReady(_) => "READREADY",
            Self::WriteBuffer(_) => "WRITEBUFFER",
            Self::IpAddress(_) => "IPADDRESS",
            Self::Control(_) => "CTRL_RESPONSE",
        }
    }

    /// Bytes of the encoded reply.
    pub fn encoded_len(&self) -> usize {
        match self {
            Self::Text(b) | Self::Memory(b) | Self::Control(b) => b.len(),
            Self::Byte(_) => 1,
            Self::ReadReady(_) => 2,
            Self::WriteBuffer(_) | Self::IpAddress(_) => 4,
        }
    }

    /// Append the reply as one contiguous run of bytes (one write).
    pub fn encode_to(&self, dst: &mut impl BufMut) -> Result<(), ReplyEncodeError> {
        let len = self.encoded_len();
        if len > MAX_REPLY_LEN {
            return Err(ReplyEncodeError::TooLong {
                kind: self.kind_name(),
                len,
            });
        }
        match self {
            Self::Text(b) | Self::Memory(b) | Self::Control(b) => dst.put_slice(b),
            Self::Byte(b) => dst.put_u8(*b),
            Self::ReadReady(r) => dst.put_slice(&r.0),
            Self::WriteBuffer(status) => {
                let bytes = status
                    .to_bytes()
                    .ok_or(ReplyEncodeError::ErrorNumberTooLarge {
                        number: status.error.map_or(0, PmacError::number),
                    })?;
                dst.put_slice(&bytes);
            }
            Self::IpAddress(address) => dst.put_slice(address),
        }
        Ok(())
    }

    /// The encoded reply as a new vector.
    pub fn to_vec(&self) -> Result<Vec<u8>, ReplyEncodeError> {
        let mut out = Vec::with_capacity(self.encoded_len());
        self.encode_to(&mut out)?;
        Ok(out)
    }
}

/// Which reply kind a request gets, by request code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReplyKind {
    /// Framed text, possibly over several packets.
    Text,
    /// One byte.
    Byte,
    /// Exactly this many raw bytes.
    Memory(u16),
    /// Two bytes.
    ReadReady,
    /// Four status bytes.
    WriteBuffer,
    /// Four address bytes.
    IpAddress,
    /// Raw text ending with the read that carries it.
    Control,
}

impl ReplyKind {
    /// The reply kind for a request code; `None` for the undocumented ones
    /// whose reply is unknown (GETLINE, WRITEERROR, FWDOWNLOAD).
    /// GETMEM's length comes from the request, so it is given here as 0.
    pub fn for_code(code: RequestCode) -> Option<Self> {
        Some(match code {
            RequestCode::GetResponse | RequestCode::GetBuffer => Self::Text,
            RequestCode::SendLine
            | RequestCode::Flush
            | RequestCode::SetMem
            | RequestCode::SetBit
            | RequestCode::SetBits
            | RequestCode::Port => Self::Byte,
            RequestCode::GetMem => Self::Memory(0),
            RequestCode::ReadReady => Self::ReadReady,
            RequestCode::WriteBuffer => Self::WriteBuffer,
            RequestCode::IpAddress => Self::IpAddress,
            RequestCode::CtrlResponse => Self::Control,
            RequestCode::GetLine | RequestCode::WriteError | RequestCode::FwDownload => {
                return None
            }
        })
    }
}

/// Server side: a text reply waiting to be sent, in packets of at most
/// 1400 bytes. The first packet answers GETRESPONSE; each later one answers
/// a GETBUFFER. A packet of the full size without a terminator tells the
/// client that more is waiting.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PendingText {
    text: Bytes,
}

impl PendingText {
    /// Hold a complete framed reply (e.g. from [`crate::text::TextReplyBuilder`]).
    pub fn new(reply: Bytes) -> Self {
        Self { text: reply }
    }

    /// Whether nothing is left to send.
    pub fn is_empty(&self) -> bool {
        self.text.is_empty()
    }

    /// Bytes left to send.
    pub fn remaining(&self) -> usize {
        self.text.len()
    }

    /// The next packet: at most `max` bytes (and never more than 1400);
    /// `None` when nothing is left.
    pub fn next_chunk(&mut self, max: usize) -> Option<Bytes> {
        if self.text.is_empty() {
            return None;
        }
        let take = self.text.len().min(max.clamp(1, MAX_REPLY_LEN));
        Some(self.text.split_to(take))
    }

    /// The READREADY reply for this state.
    pub fn read_ready(&self) -> ReadReady {
        ReadReady::new(!self.is_empty())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_buffer_status_bytes() {
        let ok = WriteBufferStatus {
            error: None,
            line: 0x0102,
        };
        assert_eq!(ok.to_bytes(), Some([0x02, 0x01, 0, 0]));
        let failed = WriteBufferStatus {
            error: Some(PmacError::ProgramStructure),
            line: 7,
        };
        assert_eq!(failed.to_bytes(), Some([7, 0, 9, 0x80]));
        assert_eq!(WriteBufferStatus::from_bytes([7, 0, 9, 0x80]), failed);
        assert_eq!(WriteBufferStatus::from_bytes([2, 1, 9, 0]), ok);
        let unencodable = WriteBufferStatus {
            error: Some(PmacError::Other(300)),
            line: 0,
        };
        assert_eq!(
            Reply::WriteBuffer(unencodable).to_vec(),
            Err(ReplyEncodeError::ErrorNumberTooLarge { number: 300 })
        );
    }

    #[test]
    fn replies_encode_byte_exact() {
        let cases: [(Reply, &[u8]); 7] = [
            (
                Reply::Text(Bytes::from_static(b"25\r50\r75\r\x06")),
                b"25\r50\r75\r\x06",
            ),
            (Reply::Byte(FLUSH_ACK), b"@"),
            (Reply::Memory(Bytes::from_static(&[1, 2, 3])), &[1, 2, 3]),
            (Reply::ReadReady(ReadReady::new(true)), &[1, 0]),
            (
                Reply::WriteBuffer(WriteBufferStatus {
                    error: Some(PmacError::DataOrUnrecognizedCommand),
                    line: 2,
                }),
                &[2, 0, 3, 0x80],
            ),
            (Reply::IpAddress([192, 168, 0, 200]), &[192, 168, 0, 200]),
            (Reply::Control(Bytes::from_static(b"800000\r")), b"800000\r"),
        ];
        for (reply, wire) in cases {
            assert_eq!(reply.to_vec().unwrap(), wire, "{reply:?}");
            assert_eq!(reply.encoded_len(), wire.len());
        }
        let too_long = Reply::Text(Bytes::from(vec![b'1'; 1401]));
        assert_eq!(
            too_long.to_vec(),
            Err(ReplyEncodeError::TooLong {
                kind: "text",
                len: 1401
            })
        );
    }

    #[test]
    fn pending_text_chunks_at_1400() {
        let mut text = vec![b'7'; 3000];
        text.push(0x06);
        let mut pending = PendingText::new(Bytes::from(text));
        assert!(pending.read_ready().text_waiting());
        assert_eq!(pending.next_chunk(2048).unwrap().len(), 1400);
        assert_eq!(pending.next_chunk(1400).unwrap().len(), 1400);
        let last = pending.next_chunk(1400).unwrap();
        assert_eq!((last.len(), last.last()), (201, Some(&0x06)));
        assert_eq!(pending.next_chunk(1400), None);
        assert!(!pending.read_ready().text_waiting());
    }
}
