//! `meshpad-server`: the plumbing every MeshPad service shares, so each binary holds only
//! its own logic.
//!
//! Owns the common flags ([`CommonArgs`]), JSON logs with a request id on every line
//! ([`telemetry`], [`request_id`]), the Prometheus exporter and the metric names
//! ([`metrics`]), `grpc.health.v1` and reflection ([`health`]), admission control
//! ([`admission`]; by priority and tenant, [`fair`]), client authentication ([`auth`]) and
//! who a request is from ([`caller`]), deadlines ([`deadline`]), serving with TLS and a graceful drain on
//! SIGTERM ([`serve`]), and channels to other services with DNS-based balancing and retries
//! ([`client`]). It does not own any service's requests or models.

#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod admission;
pub mod args;
pub mod auth;
pub mod caller;
pub mod client;
pub mod deadline;
pub mod fair;
pub mod health;
pub mod metrics;
pub mod request_id;
pub mod serve;
pub mod telemetry;

pub use admission::{Admission, Permit};
pub use args::{CommonArgs, LogFormat, ModelArgs};
pub use auth::Auth;
pub use caller::{Caller, Policy, Priority, Tenant};
pub use fair::{Bounds, FairAdmission, FairPermit};
pub use health::Health;
pub use serve::{serve, shutdown_signal, Drain};
