//! `grpc.health.v1` and server reflection (v1 and v1alpha). A service reports NOT_SERVING until its weights are
//! loaded and warmed up, and again while it drains; the overall status (`""`) follows the
//! named services.

use tonic_health::server::HealthReporter;
use tonic_health::ServingStatus;

/// The health of one server's services.
#[derive(Clone)]
pub struct Health {
    reporter: HealthReporter,
    services: Vec<&'static str>,
}

impl std::fmt::Debug for Health {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Health")
            .field("services", &self.services)
            .finish()
    }
}

impl Health {
    /// Health for `services` (full names, `meshpad.v1.Addition`), all NOT_SERVING.
    pub async fn new(
        services: &[&'static str],
    ) -> (
        Health,
        tonic_health::pb::health_server::HealthServer<impl tonic_health::pb::health_server::Health>,
    ) {
        let (reporter, service) = tonic_health::server::health_reporter();
        let h = Health {
            reporter,
            services: services.to_vec(),
        };
        h.set(false).await;
        (h, service)
    }

    /// Sets every service (and the overall status) SERVING or NOT_SERVING.
    pub async fn set(&self, serving: bool) {
        let status = if serving {
            ServingStatus::Serving
        } else {
            ServingStatus::NotServing
        };
        for s in self.services.iter().copied().chain([""]) {
            self.reporter.set_service_status(s, status).await;
        }
    }
}

/// Server reflection (`grpc.reflection.v1`) over `meshpad.v1` and `grpc.health.v1`.
pub fn reflection() -> anyhow::Result<
    tonic_reflection::server::v1::ServerReflectionServer<
        impl tonic_reflection::server::v1::ServerReflection,
    >,
> {
    Ok(reflection_builder().build_v1()?)
}

/// The same reflection as [`reflection`] under `grpc.reflection.v1alpha`, the version that
/// Python's `grpcio-reflection`, older grpcurl releases and several GUI clients speak.
pub fn reflection_v1alpha() -> anyhow::Result<
    tonic_reflection::server::v1alpha::ServerReflectionServer<
        impl tonic_reflection::server::v1alpha::ServerReflection,
    >,
> {
    Ok(reflection_builder().build_v1alpha()?)
}

fn reflection_builder() -> tonic_reflection::server::Builder<'static> {
    tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(meshpad_api::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
}
