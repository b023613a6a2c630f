//! `meshpad-api`: the `meshpad.v1` gRPC contract as Rust.
//!
//! Owns the code generated from `proto/meshpad/v1` ([`pb`]), the encoded descriptor set for
//! server reflection ([`FILE_DESCRIPTOR_SET`]), the conversions between wire messages and the
//! pipeline's types ([`convert`]: every raw field is validated on the way in and named when
//! it is wrong), and the mapping between the pipeline's errors and gRPC statuses
//! ([`status`]). It does not own servers, clients' connection handling or telemetry
//! (`meshpad-server`), nor what a request does (`meshpad-pipeline`).

#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod convert;
pub mod status;

/// Generated messages, clients and servers of package `meshpad.v1`.
#[allow(
    missing_docs,
    clippy::all,
    clippy::pedantic,
    missing_debug_implementations
)]
pub mod pb {
    tonic::include_proto!("meshpad.v1");
}

/// The encoded `FileDescriptorSet` of `meshpad.v1`, for server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/meshpad_v1_descriptor.bin"));
