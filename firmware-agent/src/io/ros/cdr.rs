//! ROS 2 serialized messages: a 4-byte encapsulation header (`00 01 00 00` = CDR little endian,
//! `00 00 00 00` = big endian) followed by the CDR payload, whose alignment counts from the end of
//! the header. This is what `ros2 bag` stores in MCAP with message encoding `cdr`, and what DDS puts
//! on the wire.

use byteorder::{BigEndian, LittleEndian};
use serde::de::DeserializeOwned;
use serde::Serialize;

const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    #[error("message is {0} bytes, shorter than the 4-byte CDR header")]
    Short(usize),
    #[error("unsupported CDR representation {0:#06x} (expected plain CDR, 0x0000 or 0x0001)")]
    Representation(u16),
    #[error("malformed CDR payload: {0}")]
    Payload(String),
}

/// Appends the little-endian CDR encoding of `msg` (header included) to `out`.
pub fn encode_into<M: Serialize>(msg: &M, out: &mut Vec<u8>) -> Result<(), CdrError> {
    out.extend_from_slice(&CDR_LE);
    cdr_encoding::to_writer::<M, LittleEndian, _>(&mut *out, msg)
        .map_err(|e| CdrError::Payload(e.to_string()))
}

pub fn encode<M: Serialize>(msg: &M) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::new();
    encode_into(msg, &mut out)?;
    Ok(out)
}

/// Decodes a message with its encapsulation header, either byte order.
pub fn decode<M: DeserializeOwned>(bytes: &[u8]) -> Result<M, CdrError> {
    if bytes.len() < 4 {
        return Err(CdrError::Short(bytes.len()));
    }
    let rep = u16::from_be_bytes([bytes[0], bytes[1]]);
    let payload = &bytes[4..];
    let r = match rep {
        0x0001 => cdr_encoding::from_bytes::<M, LittleEndian>(payload),
        0x0000 => cdr_encoding::from_bytes::<M, BigEndian>(payload),
        other => return Err(CdrError::Representation(other)),
    };
    r.map(|(m, _)| m)
        .map_err(|e| CdrError::Payload(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::ros::msgs::*;

    #[test]
    fn string_layout_is_ros2() {
        // u32 length including the NUL, the bytes, the NUL: the layout rclcpp writes.
        let b = encode(&StringMsg { data: "hi".into() }).unwrap();
        assert_eq!(b, [0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0]);
    }

    #[test]
    fn twist_is_48_bytes_of_f64() {
        let t = Twist {
            linear: Vector3 {
                x: 0.25,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: -1.5,
            },
        };
        let b = encode(&t).unwrap();
        assert_eq!(b.len(), 4 + 48);
        assert_eq!(&b[4..12], &0.25f64.to_le_bytes());
        assert_eq!(decode::<Twist>(&b).unwrap(), t);
    }

    #[test]
    fn image_round_trips_and_aligns_after_the_header() {
        let img = Image {
            header: Header::new(1.5, "camera"),
            height: 2,
            width: 3,
            encoding: "16UC1".into(),
            is_bigendian: 0,
            step: 6,
            data: (0..12).collect(),
        };
        let b = encode(&img).unwrap();
        // sec, nanosec, frame_id "camera\0" (4 + 7 = 11 bytes, padded to 12), height at payload 20.
        assert_eq!(&b[4 + 20..4 + 24], &2u32.to_le_bytes());
        assert_eq!(decode::<Image>(&b).unwrap(), img);
    }

    #[test]
    fn odometry_with_fixed_covariance_round_trips() {
        let mut o = Odometry {
            header: Header::new(3.0, "odom"),
            child_frame_id: "base_link".into(),
            ..Default::default()
        };
        o.pose.covariance.0[35] = 0.5;
        o.pose.pose.orientation = Quaternion::from_yaw(0.3);
        let b = encode(&o).unwrap();
        assert_eq!(decode::<Odometry>(&b).unwrap(), o);
    }

    #[test]
    fn big_endian_is_read() {
        let mut b = vec![0, 0, 0, 0];
        b.extend_from_slice(&3u32.to_be_bytes());
        b.extend_from_slice(b"ok\0");
        assert_eq!(decode::<StringMsg>(&b).unwrap().data, "ok");
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        assert!(matches!(decode::<Image>(&[0, 1]), Err(CdrError::Short(2))));
        assert!(matches!(
            decode::<Image>(&[0, 7, 0, 0, 1]),
            Err(CdrError::Representation(7))
        ));
        let good = encode(&Image {
            data: vec![1; 100],
            ..Default::default()
        })
        .unwrap();
        for cut in [5, 20, 40, good.len() - 1] {
            assert!(decode::<Image>(&good[..cut]).is_err(), "cut at {cut}");
        }
        // A length field claiming 4 GB.
        let mut huge = vec![0, 1, 0, 0];
        huge.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode::<StringMsg>(&huge).is_err());
    }
}
