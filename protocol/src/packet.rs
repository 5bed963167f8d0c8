//! The request packet's wire layout: the 8-byte header, its field offsets,
//! the request types and request codes, and the size limits.
//!
//! ```text
//! byte 0      RequestType  0x40 download (host → controller), 0xC0 upload
//! byte 1      Request      the request code
//! bytes 2..4  wValue       big-endian
//! bytes 4..6  wIndex       big-endian
//! bytes 6..8  wLength      big-endian: data bytes that follow (download)
//!                          or bytes wanted (upload)
//! bytes 8..   bData        at most 1492 bytes, download packets only
//! ```

use std::fmt;

/// Length of the request header.
pub const HEADER_LEN: usize = 8;
/// Most data bytes one request packet carries.
pub const MAX_DATA_LEN: usize = 1492;
/// Largest request packet: header plus data.
pub const MAX_REQUEST_LEN: usize = HEADER_LEN + MAX_DATA_LEN;
/// Largest reply packet the controller sends; longer text is fetched with
/// GETBUFFER in further packets of at most this size.
pub const MAX_REPLY_LEN: usize = 1400;
/// Most data bytes of a WRITEBUFFER request.
pub const MAX_WRITE_BUFFER_LEN: usize = 1024;
/// The TCP port a PMAC controller listens on.
pub const DEFAULT_PORT: u16 = 1025;

/// Byte ranges of the header fields.
pub mod field {
    use std::ops::Range;
    /// RequestType byte.
    pub const REQUEST_TYPE: usize = 0;
    /// Request code byte.
    pub const REQUEST: usize = 1;
    /// wValue, big-endian.
    pub const VALUE: Range<usize> = 2..4;
    /// wIndex, big-endian.
    pub const INDEX: Range<usize> = 4..6;
    /// wLength, big-endian.
    pub const LENGTH: Range<usize> = 6..8;
}

/// Direction of a request, byte 0 of the header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum RequestType {
    /// VR_DOWNLOAD: host to controller; `wLength` data bytes follow.
    Download = 0x40,
    /// VR_UPLOAD: controller to host; no data follows, `wLength` is what is wanted.
    Upload = 0xC0,
}

impl RequestType {
    /// The request type for a header byte, if it is one.
    pub fn from_byte(byte: u8) -> Option<Self> {
        match byte {
            0x40 => Some(Self::Download),
            0xC0 => Some(Self::Upload),
            _ => None,
        }
    }
}

macro_rules! request_codes {
    ($($(#[$doc:meta])* $name:ident = $value:literal, $wire:literal;)*) => {
        /// The request codes of the PMAC Ethernet protocol (header byte 1).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum RequestCode {
            $($(#[$doc])* $name = $value,)*
        }

        impl RequestCode {
            /// Every request code, in code order.
            pub const ALL: &'static [RequestCode] = &[$(RequestCode::$name,)*];

            /// The code for a header byte, if it is a known one.
            pub fn from_byte(byte: u8) -> Option<Self> {
                match byte {
                    $($value => Some(Self::$name),)*
                    _ => None,
                }
            }

            /// The name Delta Tau's documentation uses (without the `VR_PMAC_` prefix).
            pub fn name(self) -> &'static str {
                match self {
                    $(Self::$name => $wire,)*
                }
            }
        }
    };
}

request_codes! {
    /// Send one ASCII line; 1-byte ack, text then read with READREADY/GETBUFFER.
    SendLine = 0xB0, "SENDLINE";
    /// Obsolete line read (use GETBUFFER).
    GetLine = 0xB1, "GETLINE";
    /// Ethernet form of Ctrl-X: flush pending text.
    Flush = 0xB3, "FLUSH";
    /// Read DPRAM bytes.
    GetMem = 0xB4, "GETMEM";
    /// Write DPRAM bytes.
    SetMem = 0xB5, "SETMEM";
    /// Set or clear bits of a DPRAM word.
    SetBit = 0xBA, "SETBIT";
    /// Set and clear masks at an offset (not documented publicly).
    SetBits = 0xBB, "SETBITS";
    /// Read or write a host port byte.
    Port = 0xBE, "PORT";
    /// Send ASCII command line(s) and get the text reply.
    GetResponse = 0xBF, "GETRESPONSE";
    /// Ask whether text is waiting.
    ReadReady = 0xC2, "READREADY";
    /// Send a control character, get its raw reply text.
    CtrlResponse = 0xC4, "CTRL_RESPONSE";
    /// Fetch the next chunk of pending text.
    GetBuffer = 0xC5, "GETBUFFER";
    /// Download NUL-separated program lines.
    WriteBuffer = 0xC6, "WRITEBUFFER";
    /// Not documented publicly.
    WriteError = 0xC7, "WRITEERROR";
    /// Firmware download.
    FwDownload = 0xCB, "FWDOWNLOAD";
    /// Read or set the controller's IP address.
    IpAddress = 0xE0, "IPADDRESS";
}

impl fmt::Display for RequestCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} (0x{:02X})", self.name(), *self as u8)
    }
}

/// The eight header bytes as fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Byte 0 as sent (not necessarily a valid [`RequestType`]).
    pub request_type: u8,
    /// Byte 1 as sent.
    pub request: u8,
    /// wValue.
    pub value: u16,
    /// wIndex.
    pub index: u16,
    /// wLength.
    pub length: u16,
}

impl Header {
    /// Read the header fields from exactly [`HEADER_LEN`] bytes.
    pub fn parse(bytes: &[u8; HEADER_LEN]) -> Self {
        Self {
            request_type: bytes[field::REQUEST_TYPE],
            request: bytes[field::REQUEST],
            value: u16::from_be_bytes([bytes[2], bytes[3]]),
            index: u16::from_be_bytes([bytes[4], bytes[5]]),
            length: u16::from_be_bytes([bytes[6], bytes[7]]),
        }
    }

    /// The header as wire bytes.
    pub fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let [v0, v1] = self.value.to_be_bytes();
        let [i0, i1] = self.index.to_be_bytes();
        let [l0, l1] = self.length.to_be_bytes();
        [self.request_type, self.request, v0, v1, i0, i1, l0, l1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_fields_are_big_endian() {
        let header = Header {
            request_type: 0x40,
            request: 0xBF,
            value: 0x0102,
            index: 0x0304,
            length: 0x0506,
        };
        let bytes = header.to_bytes();
        assert_eq!(bytes, [0x40, 0xBF, 1, 2, 3, 4, 5, 6]);
        assert_eq!(Header::parse(&bytes), header);
    }

    #[test]
    fn every_code_maps_back_from_its_byte() {
        assert_eq!(RequestCode::ALL.len(), 16);
        for &code in RequestCode::ALL {
            assert_eq!(RequestCode::from_byte(code as u8), Some(code));
        }
        assert_eq!(RequestCode::from_byte(0xB2), None);
        assert_eq!(RequestCode::GetResponse.to_string(), "GETRESPONSE (0xBF)");
    }
}
