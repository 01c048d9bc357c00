//! `ros2msg` schemas as rosbag2 writes them into MCAP: the type's own definition, then every
//! type it uses (depth first, each once) after a line of 80 `=` and `MSG: pkg/Type`, which is
//! what Foxglove, `mcap-ros2-support` and rosbags parse.

use crate::msg::{RosMessage, NESTED};

const SEPARATOR: &str =
    "================================================================================";

fn definition_of(name: &str) -> Option<&'static str> {
    NESTED.iter().find(|(n, _)| *n == name).map(|(_, d)| *d)
}

/// The fully qualified field types (`pkg/Type`) a definition uses, in order.
fn used_types(definition: &str) -> Vec<&str> {
    definition
        .lines()
        .filter_map(|l| {
            let l = l.split('#').next()?.trim();
            let (ty, rest) = l.split_once(char::is_whitespace)?;
            // `TYPE NAME=VALUE` is a constant, never a nested type.
            if rest.contains('=') {
                return None;
            }
            let ty = ty.split('[').next()?;
            ty.contains('/').then_some(ty)
        })
        .collect()
}

/// The schema of `definition`, nested types appended.
pub fn compose(definition: &str) -> String {
    let mut out = definition.trim_end().to_string();
    let mut done: Vec<String> = Vec::new();
    let mut stack: Vec<String> = used_types(definition)
        .into_iter()
        .rev()
        .map(String::from)
        .collect();
    while let Some(name) = stack.pop() {
        if done.contains(&name) {
            continue;
        }
        let Some(def) = definition_of(&name) else {
            continue;
        };
        out.push_str(&format!("\n{SEPARATOR}\nMSG: {name}\n{}", def.trim_end()));
        done.push(name);
        for t in used_types(def).into_iter().rev() {
            stack.push(t.to_string());
        }
    }
    out.push('\n');
    out
}

/// `pkg/msg/Type`, the schema name rosbag2 uses.
pub fn type_name<M: RosMessage>() -> String {
    format!("{}/msg/{}", M::PACKAGE, M::NAME)
}

/// The schema of message type `M`.
pub fn of<M: RosMessage>() -> String {
    compose(M::DEFINITION)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg;

    #[test]
    fn nested_types_follow_once_each_and_every_one_is_known() {
        let s = of::<msg::Odometry>();
        for t in [
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/PoseWithCovariance",
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
            "geometry_msgs/TwistWithCovariance",
            "geometry_msgs/Twist",
            "geometry_msgs/Vector3",
        ] {
            assert_eq!(s.matches(&format!("MSG: {t}\n")).count(), 1, "{t} in\n{s}");
        }
        assert!(s.starts_with("std_msgs/Header header\n"));
        // Every nested type any message names has a definition.
        for def in [
            msg::PoseStamped::DEFINITION,
            msg::Image::DEFINITION,
            msg::CameraInfo::DEFINITION,
            msg::TfMessage::DEFINITION,
            msg::DiagnosticStatus::DEFINITION,
            msg::FlightData::DEFINITION,
            msg::BatteryState::DEFINITION,
            msg::PoseWithCovarianceStamped::DEFINITION,
            msg::CompressedVideo::DEFINITION,
            msg::UInt8MultiArray::DEFINITION,
            msg::DiagnosticArray::DEFINITION,
            s.as_str(),
        ] {
            for t in used_types(def) {
                assert!(definition_of(t).is_some(), "no definition for {t}");
            }
        }
        assert_eq!(type_name::<msg::TfMessage>(), "tf2_msgs/msg/TFMessage");
        // Constants are not types.
        assert!(used_types(msg::BatteryState::DEFINITION) == vec!["std_msgs/Header"]);
    }
}
