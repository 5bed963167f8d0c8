//! Byte-exact vectors for every request and reply kind: requests encode to
//! and decode from the listed bytes; replies encode (server) to and are
//! parsed (client exchange) from the listed bytes, the reference's
//! examples included.

use bytes::Bytes;
use pmac_protocol::exchange::run_exchange;
use pmac_protocol::server::decode_all;
use pmac_protocol::{
    BitAction, PmacError, ReadReady, Reply, Request, RequestDecoder, RequestRef, RequestType,
    TextReply, TextStatus, UndocumentedCode, WriteBufferStatus, FLUSH_ACK,
};

fn request_vectors() -> Vec<(Request<&'static [u8]>, Vec<u8>)> {
    let with = |header: [u8; 8], data: &[u8]| {
        let mut v = header.to_vec();
        v.extend_from_slice(data);
        v
    };
    vec![
        (
            Request::get_response(&b"ver"[..]).unwrap(),
            with([0x40, 0xBF, 0, 0, 0, 0, 0, 3], b"ver"),
        ),
        (
            Request::get_response(&b"i6=1 i3=2 ver"[..]).unwrap(),
            with([0x40, 0xBF, 0, 0, 0, 0, 0, 13], b"i6=1 i3=2 ver"),
        ),
        (
            Request::send_line(&b"#1J/"[..]).unwrap(),
            with([0x40, 0xB0, 0, 0, 0, 0, 0, 4], b"#1J/"),
        ),
        (RequestRef::flush(), vec![0x40, 0xB3, 0, 0, 0, 0, 0, 0]),
        (
            RequestRef::get_mem(0x0100, 16).unwrap(),
            vec![0xC0, 0xB4, 0x01, 0x00, 0, 0, 0, 16],
        ),
        (
            RequestRef::get_mem(0x1234, 1400).unwrap(),
            vec![0xC0, 0xB4, 0x12, 0x34, 0, 0, 0x05, 0x78],
        ),
        (
            Request::set_mem(0x0010, &[1u8, 2, 3, 4][..]).unwrap(),
            with([0x40, 0xB5, 0, 0x10, 0, 0, 0, 4], &[1, 2, 3, 4]),
        ),
        (
            RequestRef::set_bit(8, 0x0000_0201, BitAction::Set),
            with([0x40, 0xBA, 0, 8, 0, 1, 0, 4], &[0x01, 0x02, 0, 0]),
        ),
        (
            RequestRef::set_bit(8, 0x8000_0000, BitAction::Clear),
            with([0x40, 0xBA, 0, 8, 0, 0, 0, 4], &[0, 0, 0, 0x80]),
        ),
        (
            RequestRef::port_read(0x10),
            vec![0xC0, 0xBE, 0, 0x10, 0, 0, 0, 1],
        ),
        (
            RequestRef::port_write(0x10, 0x55),
            vec![0x40, 0xBE, 0, 0x10, 0, 0x55, 0, 0],
        ),
        (RequestRef::read_ready(), vec![0xC0, 0xC2, 0, 0, 0, 0, 0, 2]),
        (
            RequestRef::ctrl_response(0x02).unwrap(),
            vec![0xC0, 0xC4, 0, 0x02, 0, 0, 0, 0],
        ),
        (
            RequestRef::get_buffer(1400).unwrap(),
            vec![0xC0, 0xC5, 0, 0, 0, 0, 0x05, 0x78],
        ),
        (
            RequestRef::get_buffer(2048).unwrap(),
            vec![0xC0, 0xC5, 0, 0, 0, 0, 0x08, 0x00],
        ),
        (
            Request::write_buffer(&b"OPEN PLC 1 CLEAR\0CLOSE"[..]).unwrap(),
            with([0x40, 0xC6, 0, 0, 0, 0, 0, 22], b"OPEN PLC 1 CLEAR\0CLOSE"),
        ),
        (
            RequestRef::ip_address_read(),
            vec![0xC0, 0xE0, 0, 0, 0, 0, 0, 4],
        ),
        (
            RequestRef::ip_address_write([192, 168, 0, 200]),
            with([0x40, 0xE0, 0, 0, 0, 0, 0, 4], &[192, 168, 0, 200]),
        ),
        (
            Request::Undocumented {
                code: UndocumentedCode::SetBits,
                request_type: RequestType::Download,
                value: 0x20,
                index: 0,
                wanted: 0,
                data: &[0xFF, 0, 0, 0, 0x0F, 0, 0, 0],
            },
            with(
                [0x40, 0xBB, 0, 0x20, 0, 0, 0, 8],
                &[0xFF, 0, 0, 0, 0x0F, 0, 0, 0],
            ),
        ),
        (
            Request::Undocumented {
                code: UndocumentedCode::GetLine,
                request_type: RequestType::Upload,
                value: 0,
                index: 0,
                wanted: 1400,
                data: &[],
            },
            vec![0xC0, 0xB1, 0, 0, 0, 0, 0x05, 0x78],
        ),
    ]
}

#[test]
fn requests_encode_and_decode_byte_exact() {
    let vectors = request_vectors();
    let mut codes: Vec<u8> = vectors.iter().map(|(r, _)| r.code() as u8).collect();
    codes.sort();
    codes.dedup();
    // Every request code of reference §2 except WRITEERROR/FWDOWNLOAD,
    // which share the undocumented path tested with GETLINE and SETBITS.
    assert_eq!(codes.len(), 14);
    for (request, wire) in vectors {
        assert_eq!(request.to_vec().unwrap(), wire, "{request:?}");
        assert_eq!(request.encoded_len(), wire.len());
        let (decoded, error) = decode_all(&mut RequestDecoder::new(), &[&wire]);
        assert_eq!(error, None, "{request:?}");
        assert_eq!(decoded, [request.to_owned_request()]);
    }
}

/// The client's view of a reply to `request` arriving as `reads`.
fn client_reply(request: &Request<&[u8]>, reads: &[&[u8]]) -> Reply {
    let (sent, reply) = run_exchange(request, reads).unwrap();
    assert!(sent.is_empty());
    reply.expect("reply complete")
}

fn text_lines(reply: &Reply) -> (TextStatus, Vec<Vec<u8>>) {
    let Reply::Text(bytes) = reply else {
        panic!("not text: {reply:?}");
    };
    let text = TextReply::parse(bytes).unwrap();
    (text.status(), text.lines().map(<[u8]>::to_vec).collect())
}

#[test]
fn reference_text_examples() {
    let p_query = Request::get_response(&b"P1..3"[..]).unwrap();
    let wire = b"25\r50\r75\r\x06";
    let reply = client_reply(&p_query, &[wire]);
    assert_eq!(reply, Reply::Text(Bytes::from_static(wire)));
    assert_eq!(reply.to_vec().unwrap(), wire);
    assert_eq!(
        text_lines(&reply),
        (
            TextStatus::Ok,
            vec![b"25".to_vec(), b"50".to_vec(), b"75".to_vec()]
        )
    );

    let ver = Request::get_response(&b"ver"[..]).unwrap();
    let wire = b"1.947  \r\x06";
    let reply = client_reply(&ver, &[wire]);
    assert_eq!(reply.to_vec().unwrap(), wire);
    let (status, lines) = text_lines(&reply);
    assert_eq!((status, lines), (TextStatus::Ok, vec![b"1.947  ".to_vec()]));

    for wire in [&b"\x07ERR003\r"[..], b"\x07ERR003\r\x06"] {
        let reply = client_reply(&p_query, &[wire]);
        assert_eq!(reply.to_vec().unwrap(), wire);
        assert_eq!(
            text_lines(&reply).0,
            TextStatus::Error(PmacError::DataOrUnrecognizedCommand)
        );
    }
}

/// Reply wire bytes, the status they end with, and the solicited lines.
type TextCase = (&'static [u8], TextStatus, &'static [&'static [u8]]);

#[test]
fn text_reply_kinds() {
    let request = Request::get_response(&b"M101 M201"[..]).unwrap();
    let cases: [TextCase; 6] = [
        (b"\x06", TextStatus::Ok, &[]),
        (b"1\n-2\n\x06", TextStatus::Ok, &[b"1", b"-2"]),
        (b"1\r\n2\r\n\x06", TextStatus::Ok, &[b"1", b"2"]),
        (b"\x02HELLO\r1\r2\r\x06", TextStatus::Ok, &[b"1", b"2"]),
        (b"\x00", TextStatus::Busy, &[]),
        (
            b"1\r\x07ERR001\r",
            TextStatus::Error(PmacError::NotAllowedDuringProgram),
            &[b"1"],
        ),
    ];
    for (wire, status, lines) in cases {
        let reply = client_reply(&request, &[wire]);
        assert_eq!(reply.to_vec().unwrap(), wire);
        let expected: Vec<Vec<u8>> = lines.iter().map(|l| l.to_vec()).collect();
        assert_eq!(text_lines(&reply), (status, expected), "{wire:?}");
    }
    let Reply::Text(bytes) = client_reply(&request, &[b"\x02HELLO\r1\r\x06"]) else {
        unreachable!()
    };
    let text = TextReply::parse(&bytes).unwrap();
    assert_eq!(text.unsolicited().collect::<Vec<_>>(), [&b"HELLO"[..]]);
}

#[test]
fn text_continuation_over_getbuffer() {
    let request = Request::get_response(&b"LIST PLC 1"[..]).unwrap();
    let mut text = Vec::new();
    while text.len() < 3000 {
        text.extend_from_slice(b"M101=M101+1\r");
    }
    text.push(0x06);
    let (first, rest) = text.split_at(1400);
    let (second, third) = rest.split_at(1400);
    let (sent, reply) = run_exchange(&request, &[first, second, third]).unwrap();
    let get_buffer = [0xC0, 0xC5, 0, 0, 0, 0, 0x05, 0x78];
    assert_eq!(sent, [get_buffer, get_buffer]);
    assert_eq!(reply, Some(Reply::Text(Bytes::from(text.clone()))));

    // GETBUFFER asked with a smaller max: continuation at that size.
    let request = RequestRef::get_buffer(1000).unwrap();
    let reads: Vec<&[u8]> = text.chunks(1000).collect();
    assert_eq!(reads.len(), 4);
    let (sent, reply) = run_exchange(&request, &reads).unwrap();
    assert_eq!(sent, [[0xC0, 0xC5, 0, 0, 0, 0, 0x03, 0xE8]; 3]);
    assert_eq!(reply, Some(Reply::Text(Bytes::from(text))));
}

/// A request, its reply's wire bytes, and the reply they stand for.
type BinaryCase = (Request<&'static [u8]>, Vec<u8>, Reply);

#[test]
fn binary_reply_kinds() {
    let cases: Vec<BinaryCase> = vec![
        (
            RequestRef::get_mem(0x40, 4).unwrap(),
            vec![0x78, 0x56, 0x34, 0x00],
            Reply::Memory(Bytes::from_static(&[0x78, 0x56, 0x34, 0x00])),
        ),
        (RequestRef::flush(), vec![0x40], Reply::Byte(FLUSH_ACK)),
        (
            Request::set_mem(0, &[1u8][..]).unwrap(),
            vec![0x00],
            Reply::Byte(0),
        ),
        (
            RequestRef::set_bit(0, 1, BitAction::Set),
            vec![0x01],
            Reply::Byte(1),
        ),
        (
            Request::send_line(&b"#1K"[..]).unwrap(),
            vec![0x06],
            Reply::Byte(0x06),
        ),
        (RequestRef::port_read(3), vec![0xA5], Reply::Byte(0xA5)),
        (
            RequestRef::read_ready(),
            vec![0x01, 0x00],
            Reply::ReadReady(ReadReady::new(true)),
        ),
        (
            Request::write_buffer(&b"CLOSE"[..]).unwrap(),
            vec![0, 0, 0, 0],
            Reply::WriteBuffer(WriteBufferStatus {
                error: None,
                line: 0,
            }),
        ),
        (
            Request::write_buffer(&b"X\0Y\0BAD"[..]).unwrap(),
            vec![2, 0, 3, 0x80],
            Reply::WriteBuffer(WriteBufferStatus {
                error: Some(PmacError::DataOrUnrecognizedCommand),
                line: 2,
            }),
        ),
        (
            RequestRef::ip_address_read(),
            vec![192, 168, 0, 200],
            Reply::IpAddress([192, 168, 0, 200]),
        ),
        (
            RequestRef::ctrl_response(0x02).unwrap(),
            b"812000050401\r882000008001\r".to_vec(),
            Reply::Control(Bytes::from_static(b"812000050401\r882000008001\r")),
        ),
    ];
    for (request, wire, expected) in cases {
        assert_eq!(
            expected.to_vec().unwrap(),
            wire,
            "server side of {request:?}"
        );
        assert_eq!(client_reply(&request, &[&wire]), expected, "{request:?}");
        if !matches!(expected, Reply::Control(_)) {
            let bytewise: Vec<&[u8]> = wire.chunks(1).collect();
            assert_eq!(client_reply(&request, &bytewise), expected, "{request:?}");
        }
    }
    let status = client_reply(&RequestRef::read_ready(), &[&[0, 0]]);
    assert_eq!(status, Reply::ReadReady(ReadReady([0, 0])));
    let Reply::ReadReady(ready) = status else {
        unreachable!()
    };
    assert!(!ready.text_waiting());
}
