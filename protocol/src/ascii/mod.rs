//! Helpers for the ASCII command language a host uses over GETRESPONSE:
//! building batched command lines, parsing numeric replies, and decoding
//! the `#n?` motor status words.

mod command;
mod status;
mod values;

pub use command::{
    batch_lines, buffer_lines, command_lines, join_buffer_lines, BatchError, BatchLine,
    CommandLine, Item, Value,
};
pub use status::{MotorStatus, StatusError};
pub use values::{parse_number, parse_values, Number, NumberError, ValuesError};
