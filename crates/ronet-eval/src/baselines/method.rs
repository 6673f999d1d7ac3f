//! The registry of the classical methods and the two predictors: names, what each needs.

use serde::{Deserialize, Serialize};

/// The classical methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    IcpPo2po,
    IcpPo2pl,
    Gicp,
    Ndt,
    Kiss,
    Doppler,
    DopplerIcp,
    KissDoppler,
    /// Predictor without a sensor: identity every step.
    ZeroMotion,
    /// Predictor without a sensor: the mean step of the training split every step.
    ConstantVelocity,
}

impl Method {
    pub const ALL: [Method; 8] = [
        Method::IcpPo2po,
        Method::IcpPo2pl,
        Method::Gicp,
        Method::Ndt,
        Method::Kiss,
        Method::Doppler,
        Method::DopplerIcp,
        Method::KissDoppler,
    ];

    /// The sensorless predictors, the floor a learned model must beat.
    pub const PREDICTORS: [Method; 2] = [Method::ZeroMotion, Method::ConstantVelocity];

    pub fn name(self) -> &'static str {
        match self {
            Method::IcpPo2po => "icp-po2po",
            Method::IcpPo2pl => "icp-po2pl",
            Method::Gicp => "gicp",
            Method::Ndt => "ndt",
            Method::Kiss => "kiss",
            Method::Doppler => "doppler",
            Method::DopplerIcp => "doppler-icp",
            Method::KissDoppler => "kiss-doppler",
            Method::ZeroMotion => "zero-motion",
            Method::ConstantVelocity => "constant-velocity",
        }
    }

    /// Every name `--method` takes, comma-separated (the classical methods, the predictors, `all`).
    pub fn known_names() -> String {
        Method::ALL
            .iter()
            .chain(&Method::PREDICTORS)
            .map(|m| m.name())
            .chain(["all"])
            .collect::<Vec<_>>()
            .join(", ")
    }

    pub fn parse(name: &str) -> Option<Method> {
        Method::ALL
            .into_iter()
            .chain(Method::PREDICTORS)
            .find(|m| m.name() == name)
    }

    /// True for the methods that need radial velocities.
    pub fn needs_velocity(self) -> bool {
        matches!(
            self,
            Method::Doppler | Method::DopplerIcp | Method::KissDoppler
        )
    }
}
