//! Who a request comes from and how urgent it is: an authenticated [`Tenant`], a
//! [`Priority`], and what the tenant is allowed ([`Policy`]), bundled as the [`Caller`] that
//! admission and the addition service's batching schedule by.
//!
//! A [`Tenant`] only comes from [`crate::auth`] (a token or a client certificate checked
//! against the configuration) or, between services, from the orchestrator over mutual TLS;
//! a handler never builds one from a raw string a client sent.

use std::fmt;
use std::sync::Arc;

use tonic::metadata::MetadataMap;

/// The metadata key a client names its priority in (`interactive` or `batch`).
pub const PRIORITY_HEADER: &str = "x-meshpad-priority";
/// The metadata key the orchestrator names the caller's tenant in, on calls to the model
/// services (which trust it only because those calls come over mutual TLS in production).
pub const TENANT_HEADER: &str = "x-meshpad-tenant";

/// An authenticated tenant: the name a token or a client certificate maps to.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Tenant(Arc<str>);

/// Why a tenant name is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum TenantNameError {
    /// Empty or longer than 64 bytes.
    #[error("a tenant name has 1 to 64 characters, not {0}")]
    Length(usize),
    /// A character outside `A-Z a-z 0-9 . _ -` (names are metric labels and log fields).
    #[error("a tenant name holds only A-Z, a-z, 0-9, '.', '_' and '-'")]
    Character,
}

impl Tenant {
    /// The tenant of unauthenticated requests when authentication is off (development).
    pub fn anonymous() -> Tenant {
        Tenant(Arc::from("anonymous"))
    }

    /// A tenant named `name` after a check of its credentials (crate-internal: names come
    /// from the tenants file, a verified certificate, or a mutually authenticated peer).
    pub(crate) fn named(name: &str) -> Result<Tenant, TenantNameError> {
        if name.is_empty() || name.len() > 64 {
            return Err(TenantNameError::Length(name.len()));
        }
        if !name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b))
        {
            return Err(TenantNameError::Character);
        }
        Ok(Tenant(Arc::from(name)))
    }

    /// The name, for labels and logs.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for Tenant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// How urgent a request is: interactive work (an artist waiting) goes before batch work.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub enum Priority {
    /// Someone is waiting for the answer: served first.
    #[default]
    Interactive,
    /// Replays and pipelines: served with what interactive work leaves.
    Batch,
}

impl Priority {
    /// `interactive` or `batch`: the header value and the metric label.
    pub fn as_str(self) -> &'static str {
        match self {
            Priority::Interactive => "interactive",
            Priority::Batch => "batch",
        }
    }

    /// The priority a request's metadata asks for: interactive when it names none; an
    /// INVALID_ARGUMENT for a value other than `interactive` or `batch`.
    pub fn of(metadata: &MetadataMap) -> Result<Priority, tonic::Status> {
        let Some(v) = metadata.get(PRIORITY_HEADER) else {
            return Ok(Priority::Interactive);
        };
        match v.to_str().map(str::trim) {
            Ok(s) if s.eq_ignore_ascii_case("interactive") => Ok(Priority::Interactive),
            Ok(s) if s.eq_ignore_ascii_case("batch") => Ok(Priority::Batch),
            _ => Err(meshpad_api::status::invalid_argument(
                PRIORITY_HEADER,
                "is neither \"interactive\" nor \"batch\"",
            )),
        }
    }
}

impl fmt::Display for Priority {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What one tenant may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Policy {
    /// Every request of the tenant runs as batch, whatever it asks for.
    pub batch_only: bool,
    /// Requests of the tenant admitted or waiting at once; past it, RESOURCE_EXHAUSTED.
    pub max_concurrent: Option<usize>,
    /// The tenant's weight when places are shared between tenants (at least 1).
    pub share: u32,
}

impl Default for Policy {
    fn default() -> Policy {
        Policy {
            batch_only: false,
            max_concurrent: None,
            share: 1,
        }
    }
}

/// An authenticated request's tenant, its priority (after the tenant's policy) and policy.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Caller {
    /// Who it is.
    pub tenant: Tenant,
    /// How it is served.
    pub priority: Priority,
    /// What the tenant may do.
    pub policy: Policy,
}

impl Caller {
    /// A caller of `tenant` under `policy` asking for `asked`: a batch-only tenant runs as
    /// batch whatever it asks (a pipeline that forgets the header is slowed, not refused).
    pub fn new(tenant: Tenant, asked: Priority, policy: Policy) -> Caller {
        let priority = if policy.batch_only {
            Priority::Batch
        } else {
            asked
        };
        Caller {
            tenant,
            priority,
            policy,
        }
    }

    /// The anonymous caller of an unauthenticated server, at the priority it asks for.
    pub fn anonymous(asked: Priority) -> Caller {
        Caller::new(Tenant::anonymous(), asked, Policy::default())
    }

    /// The caller a model service hears about from the orchestrator: the tenant and priority
    /// it forwards (anonymous and interactive when absent or malformed, since the model
    /// services only schedule by them).
    pub fn forwarded(metadata: &MetadataMap) -> Caller {
        let tenant = metadata
            .get(TENANT_HEADER)
            .and_then(|v| v.to_str().ok())
            .and_then(|s| Tenant::named(s).ok())
            .unwrap_or_else(Tenant::anonymous);
        let priority = Priority::of(metadata).unwrap_or_default();
        Caller::new(tenant, priority, Policy::default())
    }

    /// Adds this caller's tenant and priority to a request to a model service.
    pub fn forward(&self, metadata: &mut MetadataMap) {
        if let Ok(v) = self.tenant.as_str().parse() {
            metadata.insert(TENANT_HEADER, v);
        }
        metadata.insert(
            PRIORITY_HEADER,
            tonic::metadata::MetadataValue::from_static(self.priority.as_str()),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tenant_names_are_label_safe() {
        assert_eq!(
            Tenant::named("artists-1.eu").unwrap().as_str(),
            "artists-1.eu"
        );
        for bad in ["", "a b", "é", "x\"y", &"x".repeat(65)] {
            assert!(Tenant::named(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn priority_is_read_from_metadata_and_bounded_by_the_policy() {
        let mut m = MetadataMap::new();
        assert_eq!(Priority::of(&m).unwrap(), Priority::Interactive);
        m.insert(PRIORITY_HEADER, "Batch".parse().unwrap());
        assert_eq!(Priority::of(&m).unwrap(), Priority::Batch);
        m.insert(PRIORITY_HEADER, "urgent".parse().unwrap());
        assert_eq!(
            Priority::of(&m).unwrap_err().code(),
            tonic::Code::InvalidArgument
        );
        let only_batch = Policy {
            batch_only: true,
            ..Policy::default()
        };
        let c = Caller::new(Tenant::anonymous(), Priority::Interactive, only_batch);
        assert_eq!(c.priority, Priority::Batch);
    }

    #[test]
    fn a_forwarded_caller_round_trips() {
        let c = Caller::new(
            Tenant::named("farm").unwrap(),
            Priority::Batch,
            Policy::default(),
        );
        let mut m = MetadataMap::new();
        c.forward(&mut m);
        assert_eq!(Caller::forwarded(&m), c);
        assert_eq!(
            Caller::forwarded(&MetadataMap::new()),
            Caller::anonymous(Priority::Interactive)
        );
    }
}
