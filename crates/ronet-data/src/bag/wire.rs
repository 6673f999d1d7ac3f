//! The ROS messages ronet reads, decoded from their two wire formats: ROS 1 serialisation
//! (little-endian, packed, strings and arrays prefixed by a `u32` length) and ROS 2's CDR (an
//! encapsulation header, then every primitive aligned to its own size, strings NUL-terminated).
//!
//! Only the fields ronet uses are decoded; a message that ends early is an error that says which
//! field was cut off.

use crate::geometry::Pose;
use nalgebra::{Quaternion, Translation3, UnitQuaternion};

/// How a message's bytes are serialised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// ROS 1 (`.bag`).
    Ros1,
    /// ROS 2 CDR (`.mcap` with message encoding `cdr`).
    Cdr,
}

/// A cursor over one message.
#[derive(Debug)]
pub struct Wire<'a> {
    data: &'a [u8],
    pos: usize,
    /// Where CDR alignment counts from (after the 4-byte encapsulation header).
    origin: usize,
    encoding: Encoding,
    big_endian: bool,
}

/// What went wrong inside one message.
pub type WireResult<T> = std::result::Result<T, String>;

impl<'a> Wire<'a> {
    pub fn new(data: &'a [u8], encoding: Encoding) -> WireResult<Wire<'a>> {
        let mut wire = Wire {
            data,
            pos: 0,
            origin: 0,
            encoding,
            big_endian: false,
        };
        if encoding == Encoding::Cdr {
            let header = wire.take(4, "the CDR encapsulation header")?;
            wire.big_endian = match header[1] {
                0x00 => true,
                0x01 => false,
                kind => {
                    return Err(format!(
                        "CDR representation {kind:#04x} is not plain CDR (0x00 big-, 0x01 little-endian)"
                    ));
                }
            };
            wire.origin = 4;
        }
        Ok(wire)
    }

    fn take(&mut self, n: usize, what: &str) -> WireResult<&'a [u8]> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        let Some(end) = end else {
            return Err(format!(
                "message ends inside {what} (needs {n} bytes at byte {} of {})",
                self.pos,
                self.data.len()
            ));
        };
        let bytes = &self.data[self.pos..end];
        self.pos = end;
        Ok(bytes)
    }

    fn align(&mut self, n: usize) {
        if self.encoding == Encoding::Cdr {
            let offset = self.pos - self.origin;
            self.pos += (n - offset % n) % n;
        }
    }

    fn array<const N: usize>(&mut self, what: &str) -> WireResult<[u8; N]> {
        self.align(N);
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N, what)?);
        if self.big_endian {
            out.reverse();
        }
        Ok(out)
    }

    pub fn u8(&mut self, what: &str) -> WireResult<u8> {
        Ok(self.take(1, what)?[0])
    }

    pub fn bool(&mut self, what: &str) -> WireResult<bool> {
        Ok(self.u8(what)? != 0)
    }

    pub fn u32(&mut self, what: &str) -> WireResult<u32> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    pub fn i32(&mut self, what: &str) -> WireResult<i32> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }

    pub fn f64(&mut self, what: &str) -> WireResult<f64> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    pub fn string(&mut self, what: &str) -> WireResult<String> {
        let len = self.u32(what)? as usize;
        let mut bytes = self.take(len, what)?;
        if self.encoding == Encoding::Cdr {
            // CDR counts the terminating NUL.
            bytes = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        }
        String::from_utf8(bytes.to_vec()).map_err(|_| format!("{what} is not UTF-8"))
    }

    /// The element count of a sequence, checked against the bytes left (each element takes at
    /// least `min_element_bytes`), so a corrupt count cannot ask for gigabytes.
    pub fn count(&mut self, what: &str, min_element_bytes: usize) -> WireResult<usize> {
        let n = self.u32(what)? as usize;
        let left = self.data.len() - self.pos;
        if n.saturating_mul(min_element_bytes) > left {
            return Err(format!(
                "{what} claims {n} elements but only {left} bytes are left"
            ));
        }
        Ok(n)
    }

    pub fn bytes(&mut self, what: &str) -> WireResult<&'a [u8]> {
        let n = self.count(what, 1)?;
        self.take(n, what)
    }

    /// `std_msgs/Header`: the stamp in nanoseconds and the frame id.
    pub fn header(&mut self) -> WireResult<Header> {
        if self.encoding == Encoding::Ros1 {
            self.u32("header.seq")?;
        }
        let sec = match self.encoding {
            Encoding::Ros1 => i64::from(self.u32("header.stamp.sec")?),
            Encoding::Cdr => i64::from(self.i32("header.stamp.sec")?),
        };
        let nsec = i64::from(self.u32("header.stamp.nsec")?);
        let frame_id = self.string("header.frame_id")?;
        Ok(Header {
            stamp_ns: sec * 1_000_000_000 + nsec,
            frame_id,
        })
    }

    /// `geometry_msgs/Pose` or `Transform`: a position (or translation) and a quaternion x y z w.
    pub fn pose(&mut self, what: &str) -> WireResult<Pose> {
        let mut v = [0.0; 7];
        for x in &mut v {
            *x = self.f64(what)?;
        }
        let q = Quaternion::new(v[6], v[3], v[4], v[5]);
        let norm = q.norm();
        if !(norm.is_finite() && (norm - 1.0).abs() < 1e-3) || v[..3].iter().any(|x| !x.is_finite())
        {
            return Err(format!(
                "{what} is not a rigid transform (position {:?}, quaternion norm {norm})",
                &v[..3]
            ));
        }
        let rotation = UnitQuaternion::from_quaternion(q);
        Ok((Translation3::new(v[0], v[1], v[2]) * rotation).to_homogeneous())
    }
}

/// `std_msgs/Header` without the sequence number.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    pub stamp_ns: i64,
    pub frame_id: String,
}

/// One `sensor_msgs/PointField`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PointFieldMsg {
    pub name: String,
    pub offset: u32,
    pub datatype: u8,
    pub count: u32,
}

/// `sensor_msgs/PointCloud2`, its data borrowed from the message.
#[derive(Debug, Clone)]
pub struct PointCloud2Msg<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointFieldMsg>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    pub data: &'a [u8],
    pub is_dense: bool,
}

impl<'a> PointCloud2Msg<'a> {
    pub fn decode(data: &'a [u8], encoding: Encoding) -> WireResult<PointCloud2Msg<'a>> {
        let mut w = Wire::new(data, encoding)?;
        let header = w.header()?;
        let height = w.u32("height")?;
        let width = w.u32("width")?;
        let n = w.count("fields", 13)?;
        let mut fields = Vec::with_capacity(n);
        for _ in 0..n {
            fields.push(PointFieldMsg {
                name: w.string("fields[].name")?,
                offset: w.u32("fields[].offset")?,
                datatype: w.u8("fields[].datatype")?,
                count: w.u32("fields[].count")?,
            });
        }
        Ok(PointCloud2Msg {
            header,
            height,
            width,
            fields,
            is_bigendian: w.bool("is_bigendian")?,
            point_step: w.u32("point_step")?,
            row_step: w.u32("row_step")?,
            data: w.bytes("data")?,
            is_dense: w.bool("is_dense")?,
        })
    }
}

/// A stamped pose of `child` in `parent`, from any of the ground-truth message types.
#[derive(Debug, Clone, PartialEq)]
pub struct StampedPose {
    pub stamp_ns: i64,
    pub parent: String,
    /// Empty when the message does not name it (`PoseStamped`).
    pub child: String,
    pub pose: Pose,
}

/// The ground-truth message types ronet reads, by their ROS 1 / ROS 2 names.
pub fn is_pose_type(datatype: &str) -> bool {
    pose_kind(datatype).is_some()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PoseKind {
    Odometry,
    PoseStamped,
    PoseWithCovarianceStamped,
    Tf,
}

fn pose_kind(datatype: &str) -> Option<PoseKind> {
    // ROS 2 names have a `/msg/` in the middle.
    let name = datatype.replace("/msg/", "/");
    match name.as_str() {
        "nav_msgs/Odometry" => Some(PoseKind::Odometry),
        "geometry_msgs/PoseStamped" => Some(PoseKind::PoseStamped),
        "geometry_msgs/PoseWithCovarianceStamped" => Some(PoseKind::PoseWithCovarianceStamped),
        "tf2_msgs/TFMessage" | "tf/tfMessage" => Some(PoseKind::Tf),
        _ => None,
    }
}

/// Whether `datatype` is `sensor_msgs/PointCloud2` (ROS 1 or ROS 2 name).
pub fn is_point_cloud2(datatype: &str) -> bool {
    matches!(
        datatype,
        "sensor_msgs/PointCloud2" | "sensor_msgs/msg/PointCloud2"
    )
}

/// The poses in one ground-truth message (a TF message holds several).
pub fn decode_poses(
    datatype: &str,
    data: &[u8],
    encoding: Encoding,
) -> WireResult<Vec<StampedPose>> {
    let Some(kind) = pose_kind(datatype) else {
        return Err(format!(
            "{datatype} is not a ground-truth type (nav_msgs/Odometry, geometry_msgs/PoseStamped, \
             geometry_msgs/PoseWithCovarianceStamped, tf2_msgs/TFMessage)"
        ));
    };
    let mut w = Wire::new(data, encoding)?;
    let one = |header: Header, child: String, pose: Pose| StampedPose {
        stamp_ns: header.stamp_ns,
        parent: header.frame_id,
        child,
        pose,
    };
    Ok(match kind {
        PoseKind::Odometry => {
            let header = w.header()?;
            let child = w.string("child_frame_id")?;
            vec![one(header, child, w.pose("pose.pose")?)]
        }
        PoseKind::PoseStamped | PoseKind::PoseWithCovarianceStamped => {
            let header = w.header()?;
            vec![one(header, String::new(), w.pose("pose")?)]
        }
        PoseKind::Tf => {
            let n = w.count("transforms", 60)?;
            let mut out = Vec::with_capacity(n);
            for _ in 0..n {
                let header = w.header()?;
                let child = w.string("transforms[].child_frame_id")?;
                out.push(one(header, child, w.pose("transforms[].transform")?));
            }
            out
        }
    })
}

/// Encoders for the same messages: the test suites and `ronet-data export` write bags with them.
pub mod encode {
    use super::{Encoding, PointCloud2Msg};
    use crate::geometry::Pose;
    use nalgebra::{Rotation3, UnitQuaternion};

    /// A message being serialised.
    #[derive(Debug)]
    pub struct Writer {
        pub out: Vec<u8>,
        encoding: Encoding,
    }

    impl Writer {
        pub fn new(encoding: Encoding) -> Writer {
            let out = match encoding {
                Encoding::Ros1 => Vec::new(),
                Encoding::Cdr => vec![0, 1, 0, 0],
            };
            Writer { out, encoding }
        }

        fn align(&mut self, n: usize) {
            if self.encoding == Encoding::Cdr {
                while !(self.out.len() - 4).is_multiple_of(n) {
                    self.out.push(0);
                }
            }
        }

        pub fn u8(&mut self, v: u8) {
            self.out.push(v);
        }

        pub fn u32(&mut self, v: u32) {
            self.align(4);
            self.out.extend(v.to_le_bytes());
        }

        pub fn f64(&mut self, v: f64) {
            self.align(8);
            self.out.extend(v.to_le_bytes());
        }

        pub fn string(&mut self, s: &str) {
            match self.encoding {
                Encoding::Ros1 => {
                    self.u32(s.len() as u32);
                    self.out.extend(s.as_bytes());
                }
                Encoding::Cdr => {
                    self.u32(s.len() as u32 + 1);
                    self.out.extend(s.as_bytes());
                    self.out.push(0);
                }
            }
        }

        pub fn header(&mut self, stamp_ns: i64, frame_id: &str) {
            if self.encoding == Encoding::Ros1 {
                self.u32(0);
            }
            self.u32(stamp_ns.div_euclid(1_000_000_000) as u32);
            self.u32(stamp_ns.rem_euclid(1_000_000_000) as u32);
            self.string(frame_id);
        }

        pub fn pose(&mut self, pose: &Pose) {
            let r = Rotation3::from_matrix_unchecked(pose.fixed_view::<3, 3>(0, 0).into_owned());
            let q = UnitQuaternion::from_rotation_matrix(&r);
            for v in [pose[(0, 3)], pose[(1, 3)], pose[(2, 3)], q.i, q.j, q.k, q.w] {
                self.f64(v);
            }
        }
    }

    /// A `sensor_msgs/PointCloud2` message (`encode(decode(bytes)) == bytes`).
    pub fn point_cloud2(encoding: Encoding, msg: &PointCloud2Msg<'_>) -> Vec<u8> {
        let mut w = Writer::new(encoding);
        w.header(msg.header.stamp_ns, &msg.header.frame_id);
        w.u32(msg.height);
        w.u32(msg.width);
        w.u32(msg.fields.len() as u32);
        for f in &msg.fields {
            w.string(&f.name);
            w.u32(f.offset);
            w.u8(f.datatype);
            w.u32(f.count);
        }
        w.u8(u8::from(msg.is_bigendian));
        w.u32(msg.point_step);
        w.u32(msg.row_step);
        w.u32(msg.data.len() as u32);
        w.out.extend(msg.data);
        w.u8(u8::from(msg.is_dense));
        w.out
    }

    /// A `nav_msgs/Odometry` (zero covariances and twist).
    pub fn odometry(
        encoding: Encoding,
        stamp_ns: i64,
        parent: &str,
        child: &str,
        pose: &Pose,
    ) -> Vec<u8> {
        let mut w = Writer::new(encoding);
        w.header(stamp_ns, parent);
        w.string(child);
        w.pose(pose);
        for _ in 0..36 + 6 + 36 {
            w.f64(0.0);
        }
        w.out
    }

    /// A `geometry_msgs/PoseStamped`.
    pub fn pose_stamped(encoding: Encoding, stamp_ns: i64, parent: &str, pose: &Pose) -> Vec<u8> {
        let mut w = Writer::new(encoding);
        w.header(stamp_ns, parent);
        w.pose(pose);
        w.out
    }

    /// A `tf2_msgs/TFMessage` of `(stamp, parent, child, pose)` transforms.
    pub fn tf_message(encoding: Encoding, transforms: &[(i64, &str, &str, Pose)]) -> Vec<u8> {
        let mut w = Writer::new(encoding);
        w.u32(transforms.len() as u32);
        for (stamp, parent, child, pose) in transforms {
            w.header(*stamp, parent);
            w.string(child);
            w.pose(pose);
        }
        w.out
    }
}
