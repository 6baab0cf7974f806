//! Quality of service per kind of topic: sensor streams best-effort (a late frame is worth less than
//! the next), commands and decisions reliable, the instruction and label names reliable and
//! transient-local (latched: a late joiner gets the last one).

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::QosProfile;

/// Sensor topics.
pub fn sensor_qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 5 })
}

/// Commands and decisions.
pub fn command_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// The instruction and the label names (latched).
pub fn latched_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}
