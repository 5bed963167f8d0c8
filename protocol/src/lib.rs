//! Sans-IO implementation of the Delta Tau PMAC Ethernet protocol.
//!
//! No sockets, no clock, no threads: bytes are passed in and out. The
//! tokio-util codecs sit behind the default `codec` feature.
