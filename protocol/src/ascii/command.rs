//! Building command lines: queries and assignments batched on one line
//! (`M102=1234 M202=-5 M101 M201`), kept under a length limit and split
//! into several lines when needed; WRITEBUFFER line payloads; splitting a
//! received command payload into lines.

use std::fmt;

use thiserror::Error;

use crate::packet::{MAX_DATA_LEN, MAX_WRITE_BUFFER_LEN};

/// A value on the right of an assignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// An integer, written in decimal.
    Int(i64),
    /// A finite float, written in plain decimal notation.
    Float(f64),
}

/// One element of a batched line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Item<'a> {
    /// A query that answers one reply line (`M101`, `#1P`).
    Query(&'a str),
    /// An assignment `name=value`; it answers nothing.
    Assign(&'a str, Value),
    /// A command that answers nothing (`#1J/`, `ENABLE PLC 1` must not be
    /// used: items cannot contain spaces).
    Command(&'a str),
}

/// A batched line cannot be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum BatchError {
    /// The item does not fit in what is left of the line.
    #[error("item of {needed} bytes does not fit: line at {len} of {limit} bytes")]
    Full {
        /// Bytes the item needs, with its separating space.
        needed: usize,
        /// Current line length.
        len: usize,
        /// The line's limit.
        limit: usize,
    },
    /// The item alone is longer than a line may be.
    #[error("item {index} of {len} bytes is longer than the {limit}-byte line limit")]
    ItemTooLong {
        /// Index of the item in the batch.
        index: usize,
        /// Its length.
        len: usize,
        /// The limit.
        limit: usize,
    },
    /// An item is empty or holds a space, control or non-ASCII byte.
    #[error("item {index}: byte 0x{byte:02X} at {offset} is not allowed (items are printable ASCII without spaces)")]
    InvalidItem {
        /// Index of the item in the batch (0 for a single push).
        index: usize,
        /// Offset in the item.
        offset: usize,
        /// The byte (0 for an empty item).
        byte: u8,
    },
    /// A float assignment that is NaN or infinite.
    #[error("item {index}: value is not finite")]
    NotFinite {
        /// Index of the item.
        index: usize,
    },
}

fn check_item_text(text: &str, index: usize) -> Result<(), BatchError> {
    if text.is_empty() {
        return Err(BatchError::InvalidItem {
            index,
            offset: 0,
            byte: 0,
        });
    }
    match text.bytes().position(|b| !(0x21..=0x7E).contains(&b)) {
        Some(offset) => Err(BatchError::InvalidItem {
            index,
            offset,
            byte: text.as_bytes()[offset],
        }),
        None => Ok(()),
    }
}

/// `fmt::Write` that only counts bytes.
struct Counter(usize);

impl fmt::Write for Counter {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        self.0 += s.len();
        Ok(())
    }
}

fn write_value(out: &mut impl fmt::Write, value: Value) -> fmt::Result {
    match value {
        Value::Int(v) => write!(out, "={v}"),
        Value::Float(v) => write!(out, "={v}"),
    }
}

/// `fmt::Write` into a vector without growing it past `limit` bytes.
struct Bounded<'b> {
    buf: &'b mut Vec<u8>,
    limit: usize,
}

impl fmt::Write for Bounded<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        if self.buf.len() + s.len() > self.limit {
            return Err(fmt::Error);
        }
        self.buf.extend_from_slice(s.as_bytes());
        Ok(())
    }
}

/// Builds one command line in a caller buffer, allocation-free: the line
/// never grows past `min(limit, 1492, buffer capacity)` bytes.
#[derive(Debug)]
pub struct CommandLine<'b> {
    buf: &'b mut Vec<u8>,
    limit: usize,
    queries: usize,
}

impl<'b> CommandLine<'b> {
    /// Start an empty line in `buf` (cleared).
    pub fn new(buf: &'b mut Vec<u8>, limit: usize) -> Self {
        buf.clear();
        let limit = limit.min(MAX_DATA_LEN).min(buf.capacity());
        Self {
            buf,
            limit,
            queries: 0,
        }
    }

    /// Append an item; on error the line is unchanged.
    pub fn push(&mut self, item: &Item<'_>) -> Result<(), BatchError> {
        let start = self.buf.len();
        let (name, value) = match *item {
            Item::Query(name) | Item::Command(name) => (name, None),
            Item::Assign(name, value) => (name, Some(value)),
        };
        check_item_text(name, 0)?;
        if let Some(Value::Float(f)) = value {
            if !f.is_finite() {
                return Err(BatchError::NotFinite { index: 0 });
            }
        }
        let value_len = value.map_or(0, |v| {
            let mut counter = Counter(0);
            // Counting cannot fail.
            let _ = write_value(&mut counter, v);
            counter.0
        });
        let needed = usize::from(start > 0) + name.len() + value_len;
        if start + needed > self.limit {
            return Err(BatchError::Full {
                needed,
                len: start,
                limit: self.limit,
            });
        }
        if start > 0 {
            self.buf.push(b' ');
        }
        self.buf.extend_from_slice(name.as_bytes());
        if let Some(v) = value {
            let mut out = Bounded {
                buf: &mut *self.buf,
                limit: start + needed,
            };
            // Fits: measured above.
            let _ = write_value(&mut out, v);
        }
        if matches!(item, Item::Query(_)) {
            self.queries += 1;
        }
        Ok(())
    }

    /// Append a query (`M101`).
    pub fn query(&mut self, name: &str) -> Result<(), BatchError> {
        self.push(&Item::Query(name))
    }

    /// Append an assignment (`M102=1234`).
    pub fn assign(&mut self, name: &str, value: Value) -> Result<(), BatchError> {
        self.push(&Item::Assign(name, value))
    }

    /// Append a command that answers nothing (`#1J/`).
    pub fn command(&mut self, text: &str) -> Result<(), BatchError> {
        self.push(&Item::Command(text))
    }

    /// How many queries the line holds: the reply lines it will get.
    pub fn queries(&self) -> usize {
        self.queries
    }

    /// The line so far.
    pub fn as_bytes(&self) -> &[u8] {
        self.buf
    }

    /// Its length.
    pub fn len(&self) -> usize {
        self.buf.len()
    }

    /// Whether it holds nothing.
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    /// Its limit.
    pub fn limit(&self) -> usize {
        self.limit
    }
}

/// One line of a batch and the reply lines it expects.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BatchLine {
    /// The command text.
    pub text: Vec<u8>,
    /// Its queries, in order: the reply has one line per query.
    pub queries: usize,
}

/// Pack `items` into as few lines of at most `limit` bytes (and 1492) as
/// their order allows. Allocates the lines; for setup and operator
/// commands. The real-time path uses [`CommandLine`] on its own buffer.
pub fn batch_lines(items: &[Item<'_>], limit: usize) -> Result<Vec<BatchLine>, BatchError> {
    let limit = limit.min(MAX_DATA_LEN);
    let mut lines = Vec::new();
    let mut buf = Vec::with_capacity(limit);
    let mut queries = 0;
    for (index, item) in items.iter().enumerate() {
        let mut pushed = CommandLine::resume(&mut buf, limit, queries).push_counted(item);
        if matches!(pushed, Err(BatchError::Full { .. })) && !buf.is_empty() {
            lines.push(BatchLine {
                text: std::mem::replace(&mut buf, Vec::with_capacity(limit)),
                queries,
            });
            pushed = CommandLine::new(&mut buf, limit).push_counted(item);
        }
        queries = pushed.map_err(|e| match e {
            BatchError::Full { needed, .. } => BatchError::ItemTooLong {
                index,
                len: needed,
                limit,
            },
            BatchError::InvalidItem { offset, byte, .. } => BatchError::InvalidItem {
                index,
                offset,
                byte,
            },
            BatchError::NotFinite { .. } => BatchError::NotFinite { index },
            other => other,
        })?;
    }
    if !buf.is_empty() {
        lines.push(BatchLine { text: buf, queries });
    }
    Ok(lines)
}

impl<'b> CommandLine<'b> {
    /// Push and return the new query count.
    fn push_counted(mut self, item: &Item<'_>) -> Result<usize, BatchError> {
        self.push(item)?;
        Ok(self.queries)
    }

    /// Continue a line already in `buf` that holds `queries` queries.
    fn resume(buf: &'b mut Vec<u8>, limit: usize, queries: usize) -> Self {
        let limit = limit.min(MAX_DATA_LEN).min(buf.capacity());
        Self {
            buf,
            limit,
            queries,
        }
    }
}

/// WRITEBUFFER payloads for program lines: NUL-separated, each payload at
/// most 1024 bytes, split between lines. A line may not contain NUL.
pub fn join_buffer_lines(lines: &[&str]) -> Result<Vec<Vec<u8>>, BatchError> {
    let mut payloads = Vec::new();
    let mut current: Vec<u8> = Vec::new();
    for (index, line) in lines.iter().enumerate() {
        if let Some(offset) = line.bytes().position(|b| b == 0) {
            return Err(BatchError::InvalidItem {
                index,
                offset,
                byte: 0,
            });
        }
        if line.len() > MAX_WRITE_BUFFER_LEN {
            return Err(BatchError::ItemTooLong {
                index,
                len: line.len(),
                limit: MAX_WRITE_BUFFER_LEN,
            });
        }
        let separator = usize::from(!current.is_empty());
        if current.len() + separator + line.len() > MAX_WRITE_BUFFER_LEN {
            payloads.push(std::mem::take(&mut current));
        }
        if !current.is_empty() {
            current.push(0);
        }
        current.extend_from_slice(line.as_bytes());
    }
    if !current.is_empty() {
        payloads.push(current);
    }
    Ok(payloads)
}

/// The lines of a WRITEBUFFER payload (NUL-separated, empty ones skipped).
pub fn buffer_lines(data: &[u8]) -> impl Iterator<Item = &[u8]> {
    data.split(|&b| b == 0).filter(|line| !line.is_empty())
}

/// The lines of a GETRESPONSE / SENDLINE payload: split at CR, LF or NUL
/// (clients end commands with CR, LF or nothing), empty ones skipped.
pub fn command_lines(data: &[u8]) -> impl Iterator<Item = &[u8]> {
    data.split(|&b| b == b'\r' || b == b'\n' || b == 0)
        .filter(|line| !line.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builds_a_batched_line_without_growing() {
        let mut buf = Vec::with_capacity(64);
        let mut line = CommandLine::new(&mut buf, 1492);
        assert_eq!(line.limit(), 64);
        line.assign("M102", Value::Int(1234)).unwrap();
        line.assign("M202", Value::Int(-5)).unwrap();
        line.assign("P10", Value::Float(-0.25)).unwrap();
        line.query("M101").unwrap();
        line.query("M201").unwrap();
        line.command("#1J/").unwrap();
        assert_eq!(
            line.as_bytes(),
            b"M102=1234 M202=-5 P10=-0.25 M101 M201 #1J/"
        );
        assert_eq!(line.queries(), 2);
        assert!(matches!(
            line.query("M1 2"),
            Err(BatchError::InvalidItem {
                offset: 2,
                byte: b' ',
                ..
            })
        ));
        assert_eq!(
            line.assign("P1", Value::Float(f64::NAN)),
            Err(BatchError::NotFinite { index: 0 })
        );
        let before = line.len();
        assert!(matches!(
            line.assign("M302", Value::Int(i64::MIN)),
            Err(BatchError::Full { .. })
        ));
        assert_eq!(line.len(), before);
        assert_eq!(buf.capacity(), 64);
    }

    #[test]
    fn batches_split_under_the_limit() {
        let names: Vec<String> = (1..=8).map(|n| format!("M{n}01")).collect();
        let mut items: Vec<Item> = names.iter().map(|n| Item::Query(n)).collect();
        items.push(Item::Assign("M102", Value::Int(32767)));
        let lines = batch_lines(&items, 16).unwrap();
        let texts: Vec<&[u8]> = lines.iter().map(|l| &l.text[..]).collect();
        assert_eq!(
            texts,
            [
                &b"M101 M201 M301"[..],
                b"M401 M501 M601",
                b"M701 M801",
                b"M102=32767"
            ]
        );
        assert_eq!(
            lines.iter().map(|l| l.queries).collect::<Vec<_>>(),
            [3, 3, 2, 0]
        );
        assert!(lines.iter().all(|l| l.text.len() <= 16));
        assert!(matches!(
            batch_lines(&[Item::Query("M1"), Item::Query("M1234567890123456")], 16),
            Err(BatchError::ItemTooLong { index: 1, .. })
        ));
        assert!(matches!(
            batch_lines(&[Item::Query("M1"), Item::Query("")], 16),
            Err(BatchError::InvalidItem { index: 1, .. })
        ));
    }

    #[test]
    fn buffer_and_command_lines() {
        let long = "X".repeat(600);
        let payloads = join_buffer_lines(&["OPEN PLC 1 CLEAR", &long, &long, "CLOSE"]).unwrap();
        assert_eq!(payloads.len(), 2);
        assert!(payloads.iter().all(|p| p.len() <= 1024));
        let lines: Vec<&[u8]> = payloads.iter().flat_map(|p| buffer_lines(p)).collect();
        assert_eq!(
            lines,
            [
                b"OPEN PLC 1 CLEAR",
                long.as_bytes(),
                long.as_bytes(),
                b"CLOSE"
            ]
        );
        let lines: Vec<&[u8]> = command_lines(b"i6=1 i3=2\r\nver\n").collect();
        assert_eq!(lines, [&b"i6=1 i3=2"[..], b"ver"]);
    }
}
