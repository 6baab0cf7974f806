//! The agent's outputs as recorded messages, on the robot file's topics (the same the node
//! publishes): `cmd_vel` (`Twist` or `TwistStamped`), the decision record, the value map, the path.

use crate::config::RosConfig;
use crate::io::mcap::bag::{BagError, BagWriter};
use crate::io::ros::msgs::{Header, StringMsg, Twist, TwistStamped};
use crate::io::session::Output;

/// Writes one output on its configured topic.
pub fn write_output(w: &mut BagWriter, ros: &RosConfig, o: &Output) -> Result<(), BagError> {
    let ns = |t: f64| (t.max(0.0) * 1e9).round() as u64;
    let t = &ros.topics;
    match o {
        Output::CmdVel { stamp, v, w: wz } => {
            let twist = Twist::planar(*v as f64, *wz as f64);
            let topic = ros.resolve(&t.cmd_vel);
            if ros.twist_stamped {
                let msg = TwistStamped {
                    header: Header::new(*stamp, &ros.base_frame),
                    twist,
                };
                w.write(&topic, ns(*stamp), &msg)
            } else {
                w.write(&topic, ns(*stamp), &twist)
            }
        }
        Output::Decision { stamp, json } => w.write(
            &ros.resolve(&t.decision),
            ns(*stamp),
            &StringMsg { data: json.clone() },
        ),
        Output::ValueMap { stamp, grid } => w.write(&ros.resolve(&t.value_map), ns(*stamp), grid),
        Output::Path { stamp, path } => w.write(&ros.resolve(&t.path), ns(*stamp), path),
        Output::Status { stamp, json } => w.write(
            &ros.resolve(&t.status),
            ns(*stamp),
            &StringMsg { data: json.clone() },
        ),
    }
}

pub fn output_name(o: &Output) -> &'static str {
    match o {
        Output::CmdVel { .. } => "cmd_vel",
        Output::Decision { .. } => "decision",
        Output::ValueMap { .. } => "value_map",
        Output::Path { .. } => "path",
        Output::Status { .. } => "status",
    }
}
