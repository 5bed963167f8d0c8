//! A newline-delimited reader with a hard bound on line length. An overlong
//! line is reported once and then skipped up to its newline, so the buffer
//! never grows past the bound. Hand-written because tokio-util's LinesCodec
//! ends the stream after an overlong or non-UTF-8 line, and the socket must
//! stay usable after both.

use tokio::io::{AsyncBufRead, AsyncBufReadExt};

/// One item read from the connection.
#[derive(Debug, PartialEq, Eq)]
pub enum Frame<'a> {
    /// A complete line without its `\n` (and without a trailing `\r`).
    Line(&'a [u8]),
    /// A line exceeded the bound; its bytes up to the next newline are
    /// discarded without being buffered.
    Overlong,
}

/// Reads bounded lines from an `AsyncBufRead`.
#[derive(Debug)]
pub struct LineReader<R> {
    inner: R,
    max: usize,
    line: Vec<u8>,
    discarding: bool,
}

impl<R: AsyncBufRead + Unpin> LineReader<R> {
    /// `max` is the longest accepted line in bytes, newline excluded.
    pub fn new(inner: R, max: usize) -> Self {
        Self {
            inner,
            max,
            line: Vec::with_capacity(max.min(4096)),
            discarding: false,
        }
    }

    /// The next frame, or `None` at end of stream (a final unterminated
    /// line is returned first).
    pub async fn next(&mut self) -> std::io::Result<Option<Frame<'_>>> {
        self.line.clear();
        loop {
            let buf = self.inner.fill_buf().await?;
            if buf.is_empty() {
                if self.discarding || self.line.is_empty() {
                    return Ok(None);
                }
                return Ok(Some(Frame::Line(trim_cr(&self.line))));
            }
            let newline = buf.iter().position(|&b| b == b'\n');
            if self.discarding {
                match newline {
                    Some(i) => {
                        self.inner.consume(i + 1);
                        self.discarding = false;
                    }
                    None => {
                        let n = buf.len();
                        self.inner.consume(n);
                    }
                }
                continue;
            }
            let take = newline.unwrap_or(buf.len());
            if self.line.len() + take > self.max {
                // Report now; skip the rest of this line on later calls.
                match newline {
                    Some(i) => self.inner.consume(i + 1),
                    None => {
                        let n = buf.len();
                        self.inner.consume(n);
                        self.discarding = true;
                    }
                }
                self.line.clear();
                return Ok(Some(Frame::Overlong));
            }
            self.line.extend_from_slice(&buf[..take]);
            match newline {
                Some(i) => {
                    self.inner.consume(i + 1);
                    return Ok(Some(Frame::Line(trim_cr(&self.line))));
                }
                None => {
                    self.inner.consume(take);
                }
            }
        }
    }
}

fn trim_cr(line: &[u8]) -> &[u8] {
    line.strip_suffix(b"\r").unwrap_or(line)
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn frames(input: &[u8], max: usize, chunk: usize) -> Vec<Option<Vec<u8>>> {
        // A reader that hands out `chunk` bytes at a time.
        let reader = tokio::io::BufReader::with_capacity(chunk, input);
        let mut lines = LineReader::new(reader, max);
        let mut out = vec![];
        while let Some(f) = lines.next().await.unwrap() {
            out.push(match f {
                Frame::Line(l) => Some(l.to_vec()),
                Frame::Overlong => None,
            });
        }
        out
    }

    #[tokio::test]
    async fn splits_bounds_and_recovers() {
        for chunk in [1, 3, 7, 64] {
            let got = frames(b"ab\nabcdefgh\ncd\r\n\nxyzxyzxyz", 5, chunk).await;
            assert_eq!(
                got,
                vec![
                    Some(b"ab".to_vec()),
                    None,
                    Some(b"cd".to_vec()),
                    Some(vec![]),
                    None
                ],
                "chunk {chunk}"
            );
        }
    }

    #[tokio::test]
    async fn exact_bound_is_accepted() {
        let got = frames(b"12345\n123456\n", 5, 2).await;
        assert_eq!(got, vec![Some(b"12345".to_vec()), None]);
    }
}
