//! The protobuf wire format by hand for the control loop's messages: a step request decoded
//! straight into buffers that a stream (or a worker thread) keeps from one message to the next,
//! and a step's answer encoded straight from the core's [`StepOutput`]. prost gives every
//! repeated field, every 3-vector of every obstacle included, its own `Vec`, and builds the
//! answer as some fifty of them; here a valid message allocates nothing.
//!
//! The decoder takes what prost takes, with prost's meaning (repeated fields packed or not and
//! concatenated, the last value of a scalar, repeated occurrences of a message merged, a oneof
//! replaced by a new member, unknown fields skipped), for the encodings clients send. It gives
//! up ([`Declined`]) on anything else: malformed bytes, groups, a convex obstacle, a vector
//! longer than any valid one, more obstacles than the server takes. The caller then decodes
//! with prost and converts as before, so that every refusal is prost's or the conversion's,
//! with the same message; the conversion ([`crate::convert`]) is shared, through its views.
//! Each obstacle is converted as soon as its bytes are read (into the core's `Obstacle`, kept
//! from one message to the next), the first refusal held back until the step's checks reach
//! the obstacles, so that the first error is the one prost's message would give.
//! `server/tests/fuzz.rs` checks both ways answer byte for byte the same on mutated messages.
//!
//! The encoder writes what prost writes for the message `convert::step_output_to_proto`
//! makes, byte for byte (fields in number order, zeros and empty fields left out).

use bytes::BufMut;
use linkavoid::{ActivePoint, Error, Obstacle, Proximity, RobotModel, StepOutput, StepStatus};
use linkavoid_proto::v1 as pb;
use nalgebra::Isometry3;
use prost::encoding::{decode_varint, encode_varint, encoded_len_varint};

use crate::convert::{ObstacleView, PoseView, RowsView, ShapeView, TaskView};

/// The hand decoder does not take this message; prost decodes it instead.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Declined;

type Taken = Result<(), Declined>;

const VARINT: u64 = 0;
const FIXED64: u64 = 1;
const DELIMITED: u64 = 2;
const FIXED32: u64 = 5;

/// The next field's number and wire type. prost's rules for a key are a varint within u32 (a
/// one-byte key always is: checked for longer ones only), a field number from 1 and a wire type
/// it knows (groups are declined here). The last two are checked where a field is read: every
/// field a decoder below reads has a number from 1 and takes only its own wire types, and
/// [`skip`] checks the fields it is given, so a key of field 0 or of an unknown wire type is
/// declined all the same, without two tests on every key.
#[inline(always)]
fn key(buf: &mut &[u8]) -> Result<(u64, u64), Declined> {
    let key = match buf.split_first() {
        Some((&byte, rest)) if byte < 0x80 => {
            *buf = rest;
            u64::from(byte)
        }
        _ => {
            let (key, rest) = varint_of_several_bytes(buf)?;
            if key > u64::from(u32::MAX) {
                return Err(Declined);
            }
            *buf = rest;
            key
        }
    };
    Ok((key >> 3, key & 7))
}

/// A varint; one byte (every key and most lengths here) read without prost's general loop.
#[inline(always)]
fn varint(buf: &mut &[u8]) -> Result<u64, Declined> {
    match buf.split_first() {
        Some((&byte, rest)) if byte < 0x80 => {
            *buf = rest;
            Ok(u64::from(byte))
        }
        _ => {
            let (value, rest) = varint_of_several_bytes(buf)?;
            *buf = rest;
            Ok(value)
        }
    }
}

/// prost's loop for a varint of more than one byte (or none). The slice goes in and comes
/// back by value: were its address handed to prost, every caller's cursor would have to live
/// in memory rather than in registers.
#[cold]
#[inline(never)]
fn varint_of_several_bytes(mut buf: &[u8]) -> Result<(u64, &[u8]), Declined> {
    let value = decode_varint(&mut buf).map_err(|_| Declined)?;
    Ok((value, buf))
}

#[inline(always)]
fn fixed64(buf: &mut &[u8]) -> Result<f64, Declined> {
    let (value, rest) = buf.split_first_chunk::<8>().ok_or(Declined)?;
    *buf = rest;
    Ok(f64::from_le_bytes(*value))
}

#[inline(always)]
fn delimited<'a>(buf: &mut &'a [u8]) -> Result<&'a [u8], Declined> {
    let len = usize::try_from(varint(buf)?).map_err(|_| Declined)?;
    if len > buf.len() {
        return Err(Declined);
    }
    let (field, rest) = buf.split_at(len);
    *buf = rest;
    Ok(field)
}

/// A field of type `wire` this decoder does not read (prost skips them too); a key of field 0
/// or of a wire type prost does not know (or a group) is declined.
#[inline]
fn skip(tag: u64, wire: u64, buf: &mut &[u8]) -> Taken {
    if tag == 0 {
        return Err(Declined);
    }
    let len = match wire {
        VARINT => return varint(buf).map(drop),
        FIXED64 => 8,
        FIXED32 => 4,
        DELIMITED => return delimited(buf).map(drop),
        _ => return Err(Declined),
    };
    *buf = buf.get(len..).ok_or(Declined)?;
    Ok(())
}

/// A message field: wire type 2.
#[inline(always)]
fn message<'a>(wire: u64, buf: &mut &'a [u8]) -> Result<&'a [u8], Declined> {
    if wire != DELIMITED {
        return Err(Declined);
    }
    delimited(buf)
}

/// A `double` field.
#[inline(always)]
fn double(wire: u64, buf: &mut &[u8]) -> Result<f64, Declined> {
    if wire != FIXED64 {
        return Err(Declined);
    }
    fixed64(buf)
}

/// A `repeated double` field, packed or not, each value given to `push`.
#[inline]
fn doubles(wire: u64, buf: &mut &[u8], mut push: impl FnMut(f64) -> Taken) -> Taken {
    match wire {
        FIXED64 => push(fixed64(buf)?),
        DELIMITED => {
            let mut packed = delimited(buf)?;
            while !packed.is_empty() {
                push(fixed64(&mut packed)?)?;
            }
            Ok(())
        }
        _ => Err(Declined),
    }
}

/// A `repeated bool` field, packed or not.
#[inline]
fn bools(wire: u64, buf: &mut &[u8], mut push: impl FnMut(bool) -> Taken) -> Taken {
    match wire {
        VARINT => push(varint(buf)? != 0),
        DELIMITED => {
            let mut packed = delimited(buf)?;
            while !packed.is_empty() {
                push(varint(&mut packed)? != 0)?;
            }
            Ok(())
        }
        _ => Err(Declined),
    }
}

/// An `int32` (or enum) field: the varint's low 32 bits, as prost reads it.
#[inline]
fn int32(wire: u64, buf: &mut &[u8]) -> Result<i32, Declined> {
    if wire != VARINT {
        return Err(Declined);
    }
    Ok(varint(buf)? as i32)
}

/// The values of a repeated field no valid message has more than `N` of (a 3-vector, a
/// quaternion, a row mask): more is declined, and prost's decoding then names the field.
#[derive(Debug, Clone, Copy)]
pub struct Few<T, const N: usize> {
    values: [T; N],
    len: usize,
}

impl<T: Copy + Default, const N: usize> Default for Few<T, N> {
    fn default() -> Self {
        Self {
            values: [T::default(); N],
            len: 0,
        }
    }
}

impl<T: Copy, const N: usize> Few<T, N> {
    #[inline]
    fn push(&mut self, value: T) -> Taken {
        *self.values.get_mut(self.len).ok_or(Declined)? = value;
        self.len += 1;
        Ok(())
    }

    fn as_slice(&self) -> &[T] {
        &self.values[..self.len]
    }
}

impl<const N: usize> Few<f64, N> {
    /// A `repeated double` field, packed or not: the packed values are counted against the room
    /// left once, then copied without a check each.
    #[inline(always)]
    fn merge(&mut self, wire: u64, buf: &mut &[u8]) -> Taken {
        if wire != DELIMITED {
            return doubles(wire, buf, |v| self.push(v));
        }
        let packed = delimited(buf)?;
        // The common case: all `N` values in one packed field, copied whole.
        if self.len == 0 && packed.len() == 8 * N {
            for (slot, bytes) in self.values.iter_mut().zip(packed.as_chunks::<8>().0) {
                *slot = f64::from_le_bytes(*bytes);
            }
            self.len = N;
            return Ok(());
        }
        let (values, rest) = packed.as_chunks::<8>();
        let room = &mut self.values[self.len..];
        if !rest.is_empty() || values.len() > room.len() {
            return Err(Declined);
        }
        for (slot, bytes) in room.iter_mut().zip(values) {
            *slot = f64::from_le_bytes(*bytes);
        }
        self.len += values.len();
        Ok(())
    }
}

type Vec3 = Few<f64, 3>;

/// `Pose`.
#[derive(Debug, Clone, Copy, Default)]
struct PoseFields {
    position: Vec3,
    orientation: Few<f64, 4>,
}

/// Little-endian doubles from `bytes` into `slots`, as many as both hold.
#[inline(always)]
fn copy_doubles(slots: &mut [f64], bytes: &[u8]) {
    for (slot, bytes) in slots.iter_mut().zip(bytes.as_chunks::<8>().0) {
        *slot = f64::from_le_bytes(*bytes);
    }
}

/// The bytes of a `Pose` as prost (and every encoder that writes fields in order and packs
/// them) writes a whole one: `position`, key and length then three values, `orientation`, key
/// and length then four.
const WHOLE_POSE_LEN: usize = 2 + 24 + 2 + 32;

impl PoseFields {
    /// A pose laid out as [`WHOLE_POSE_LEN`] says, its two fields read at their places (which is
    /// what [`Self::merge`]'s loop would read from them), or `None` for another layout.
    #[inline(always)]
    fn whole(bytes: &[u8; WHOLE_POSE_LEN]) -> Option<Self> {
        if bytes[..2] != [key_byte(1, DELIMITED), 24]
            || bytes[26..28] != [key_byte(2, DELIMITED), 32]
        {
            return None;
        }
        let mut pose = Self::default();
        copy_doubles(&mut pose.position.values, &bytes[2..26]);
        copy_doubles(&mut pose.orientation.values, &bytes[28..]);
        pose.position.len = 3;
        pose.orientation.len = 4;
        Some(pose)
    }

    #[inline(always)]
    fn merge(&mut self, mut buf: &[u8]) -> Taken {
        // The first occurrence, whole.
        if self.position.len == 0 && self.orientation.len == 0 {
            if let Some(whole) = buf.try_into().ok().and_then(Self::whole) {
                *self = whole;
                return Ok(());
            }
        }
        while !buf.is_empty() {
            match key(&mut buf)? {
                (1, wire) => self.position.merge(wire, &mut buf)?,
                (2, wire) => self.orientation.merge(wire, &mut buf)?,
                (tag, wire) => skip(tag, wire, &mut buf)?,
            }
        }
        Ok(())
    }

    #[inline(always)]
    fn view(&self) -> PoseView<'_> {
        PoseView {
            position: self.position.as_slice(),
            orientation: self.orientation.as_slice(),
        }
    }
}

/// `Obstacle.shape`; a convex obstacle is declined.
#[derive(Debug, Clone, Copy, Default)]
enum ShapeFields {
    #[default]
    Missing,
    Sphere {
        radius: f64,
    },
    Box {
        half_extents: Vec3,
    },
    Capsule {
        half_length: f64,
        radius: f64,
    },
    Cylinder {
        half_length: f64,
        radius: f64,
    },
}

/// `Obstacle`: one occurrence of `obstacles`, decoded on the stack and converted at once.
#[derive(Debug, Clone, Copy, Default)]
struct ObstacleFields {
    shape: ShapeFields,
    pose: Option<PoseFields>,
    velocity: Vec3,
}

/// The two `double` fields (1 and 2) of a capsule or cylinder, merged into `a` and `b`.
#[inline(always)]
fn merge_two_doubles(a: &mut f64, b: &mut f64, mut buf: &[u8]) -> Taken {
    while !buf.is_empty() {
        match key(&mut buf)? {
            (1, wire) => *a = double(wire, &mut buf)?,
            (2, wire) => *b = double(wire, &mut buf)?,
            (tag, wire) => skip(tag, wire, &mut buf)?,
        }
    }
    Ok(())
}

/// A little-endian `double`.
#[inline(always)]
fn le_f64(bytes: &[u8]) -> Option<f64> {
    Some(f64::from_le_bytes(bytes.try_into().ok()?))
}

impl ObstacleFields {
    /// An obstacle laid out as prost (and every encoder that writes fields in number order,
    /// packed, zeros left out) writes one with a shape, a pose and perhaps a velocity: each field
    /// read at its place, which is what [`Self::merge`]'s loop would read from them; `None` for
    /// any other layout (a zero left out, a convex obstacle, fields repeated or out of order).
    #[inline(always)]
    fn whole(buf: &[u8]) -> Option<Self> {
        let ([shape_key, shape_len], rest) = buf.split_first_chunk::<2>()?;
        let (shape, rest) = rest.split_at_checked(usize::from(*shape_len))?;
        let two_doubles = |shape: &[u8]| match shape {
            [0x09, a @ .., 0x11, _, _, _, _, _, _, _, _] if a.len() == 8 => {
                Some((le_f64(a)?, le_f64(&shape[10..])?))
            }
            _ => None,
        };
        let shape = match (*shape_key, shape) {
            (0x0a, [0x09, radius @ ..]) => ShapeFields::Sphere {
                radius: le_f64(radius)?,
            },
            (0x12, [0x0a, 24, values @ ..]) if values.len() == 24 => {
                let mut half_extents = Vec3::default();
                copy_doubles(&mut half_extents.values, values);
                half_extents.len = 3;
                ShapeFields::Box { half_extents }
            }
            (0x1a, _) => {
                let (half_length, radius) = two_doubles(shape)?;
                ShapeFields::Capsule {
                    half_length,
                    radius,
                }
            }
            (0x22, _) => {
                let (half_length, radius) = two_doubles(shape)?;
                ShapeFields::Cylinder {
                    half_length,
                    radius,
                }
            }
            _ => return None,
        };
        let ([0x32, 60], rest) = rest.split_first_chunk::<2>()? else {
            return None;
        };
        let (pose, rest) = rest.split_first_chunk::<WHOLE_POSE_LEN>()?;
        let mut velocity = Vec3::default();
        match rest {
            [] => {}
            [0x3a, 24, values @ ..] if values.len() == 24 => {
                copy_doubles(&mut velocity.values, values);
                velocity.len = 3;
            }
            _ => return None,
        }
        Some(Self {
            shape,
            pose: Some(PoseFields::whole(pose)?),
            velocity,
        })
    }

    fn merge(&mut self, mut buf: &[u8]) -> Taken {
        while !buf.is_empty() {
            let (tag, wire) = key(&mut buf)?;
            // A oneof member merges into the same member, or replaces another with a new one.
            match tag {
                1 => {
                    let mut field = message(wire, &mut buf)?;
                    if !matches!(self.shape, ShapeFields::Sphere { .. }) {
                        self.shape = ShapeFields::Sphere { radius: 0.0 };
                    }
                    if let ShapeFields::Sphere { radius } = &mut self.shape {
                        while !field.is_empty() {
                            match key(&mut field)? {
                                (1, wire) => *radius = double(wire, &mut field)?,
                                (tag, wire) => skip(tag, wire, &mut field)?,
                            }
                        }
                    }
                }
                2 => {
                    let mut field = message(wire, &mut buf)?;
                    if !matches!(self.shape, ShapeFields::Box { .. }) {
                        self.shape = ShapeFields::Box {
                            half_extents: Vec3::default(),
                        };
                    }
                    if let ShapeFields::Box { half_extents } = &mut self.shape {
                        while !field.is_empty() {
                            match key(&mut field)? {
                                (1, wire) => half_extents.merge(wire, &mut field)?,
                                (tag, wire) => skip(tag, wire, &mut field)?,
                            }
                        }
                    }
                }
                3 => {
                    let field = message(wire, &mut buf)?;
                    if !matches!(self.shape, ShapeFields::Capsule { .. }) {
                        self.shape = ShapeFields::Capsule {
                            half_length: 0.0,
                            radius: 0.0,
                        };
                    }
                    if let ShapeFields::Capsule {
                        half_length,
                        radius,
                    } = &mut self.shape
                    {
                        merge_two_doubles(half_length, radius, field)?;
                    }
                }
                4 => {
                    let field = message(wire, &mut buf)?;
                    if !matches!(self.shape, ShapeFields::Cylinder { .. }) {
                        self.shape = ShapeFields::Cylinder {
                            half_length: 0.0,
                            radius: 0.0,
                        };
                    }
                    if let ShapeFields::Cylinder {
                        half_length,
                        radius,
                    } = &mut self.shape
                    {
                        merge_two_doubles(half_length, radius, field)?;
                    }
                }
                // Convex points are unbounded and their hull is the step's cost anyway.
                5 => return Err(Declined),
                6 => self
                    .pose
                    .get_or_insert_with(PoseFields::default)
                    .merge(message(wire, &mut buf)?)?,
                7 => self.velocity.merge(wire, &mut buf)?,
                _ => skip(tag, wire, &mut buf)?,
            }
        }
        Ok(())
    }

    /// The view the conversion takes.
    #[inline(always)]
    fn view(&self) -> ObstacleView<'_> {
        ObstacleView {
            shape: match &self.shape {
                ShapeFields::Missing => ShapeView::Missing,
                ShapeFields::Sphere { radius } => ShapeView::Sphere { radius: *radius },
                ShapeFields::Box { half_extents } => ShapeView::Box {
                    half_extents: half_extents.as_slice(),
                },
                ShapeFields::Capsule {
                    half_length,
                    radius,
                } => ShapeView::Capsule {
                    half_length: *half_length,
                    radius: *radius,
                },
                ShapeFields::Cylinder {
                    half_length,
                    radius,
                } => ShapeView::Cylinder {
                    half_length: *half_length,
                    radius: *radius,
                },
            },
            pose: self.pose.as_ref().map(PoseFields::view),
            velocity: self.velocity.as_slice(),
        }
    }
}

/// `TaskRows`.
#[derive(Debug, Clone, Copy, Default)]
struct RowsFields {
    set: i32,
    mask: Few<bool, 6>,
}

impl RowsFields {
    fn merge(&mut self, mut buf: &[u8]) -> Taken {
        while !buf.is_empty() {
            match key(&mut buf)? {
                (1, wire) => self.set = int32(wire, &mut buf)?,
                (2, wire) => bools(wire, &mut buf, |v| self.mask.push(v))?,
                (tag, wire) => skip(tag, wire, &mut buf)?,
            }
        }
        Ok(())
    }

    fn view(&self) -> RowsView<'_> {
        RowsView {
            set: self.set,
            mask: self.mask.as_slice(),
        }
    }
}

/// `Task.kind`: the four members, each its vectors and (twist, pose) its rows.
#[derive(Debug, Clone, Copy, Default)]
struct TaskFields {
    /// 0: none, else the member's field number.
    kind: u64,
    first: Vec3,
    second: Few<f64, 4>,
    rows: Option<RowsFields>,
}

impl TaskFields {
    fn merge(&mut self, mut buf: &[u8]) -> Taken {
        while !buf.is_empty() {
            let (tag, wire) = key(&mut buf)?;
            if !(1..=4).contains(&tag) {
                skip(tag, wire, &mut buf)?;
                continue;
            }
            let mut field = message(wire, &mut buf)?;
            if self.kind != tag {
                *self = TaskFields {
                    kind: tag,
                    ..Default::default()
                };
            }
            // velocity {linear = 1}, goal {position = 1}, twist {linear = 1, angular = 2,
            // rows = 3}, pose {position = 1, orientation = 2, rows = 3}.
            while !field.is_empty() {
                match (tag, key(&mut field)?) {
                    (_, (1, wire)) => self.first.merge(wire, &mut field)?,
                    (3 | 4, (2, wire)) => self.second.merge(wire, &mut field)?,
                    (3 | 4, (3, wire)) => self
                        .rows
                        .get_or_insert_with(RowsFields::default)
                        .merge(message(wire, &mut field)?)?,
                    (_, (inner, wire)) => skip(inner, wire, &mut field)?,
                }
            }
        }
        // A twist's angular part has 3 values; a fourth is refused with prost's message.
        if self.kind == 3 && self.second.len > 3 {
            return Err(Declined);
        }
        Ok(())
    }

    fn view(&self) -> TaskView<'_> {
        let rows = self.rows.as_ref().map(RowsFields::view);
        match self.kind {
            1 => TaskView::Velocity {
                linear: self.first.as_slice(),
            },
            2 => TaskView::Goal {
                position: self.first.as_slice(),
            },
            3 => TaskView::Twist {
                linear: self.first.as_slice(),
                angular: self.second.as_slice(),
                rows,
            },
            4 => TaskView::Pose {
                position: self.first.as_slice(),
                orientation: self.second.as_slice(),
                rows,
            },
            _ => TaskView::Missing,
        }
    }
}

/// `Params`: every field a scalar, so prost's own message holds it without allocating.
fn merge_params(params: &mut pb::Params, mut buf: &[u8]) -> Taken {
    while !buf.is_empty() {
        let (tag, wire) = key(&mut buf)?;
        let slot = match tag {
            1 => &mut params.influence_distance,
            2 => &mut params.link_gain,
            3 => &mut params.link_rate,
            4 => &mut params.max_repulsion_speed,
            5 => &mut params.critical_distance,
            6 => &mut params.attractive_gain,
            7 => &mut params.end_effector_repulsive_gain,
            8 => &mut params.max_end_effector_speed,
            9 => &mut params.damping,
            10 => &mut params.singular_value_threshold,
            11 => {
                params.mode = int32(wire, &mut buf)?;
                continue;
            }
            12 => &mut params.velocity_limit_fraction,
            13 => &mut params.position_limit_margin,
            14 => {
                if wire != VARINT {
                    return Err(Declined);
                }
                params.safety_layer = Some(varint(&mut buf)? != 0);
                continue;
            }
            15 => &mut params.damper_gain,
            16 => &mut params.stopping_distance,
            17 => &mut params.goal_repulsion_exponent,
            18 => &mut params.orientation_gain,
            19 => &mut params.max_end_effector_angular_speed,
            _ => {
                skip(tag, wire, &mut buf)?;
                continue;
            }
        };
        *slot = Some(double(wire, &mut buf)?);
    }
    Ok(())
}

/// A `ComputeJointVelocitiesRequest` (and a stream message around it) decoded into buffers
/// kept from one message to the next.
#[derive(Debug, Default)]
pub struct StepFields {
    /// `StreamJointVelocitiesRequest.sequence`.
    pub sequence: u64,
    /// Whether `StreamJointVelocitiesRequest.request` was present.
    pub has_request: bool,
    /// The last robot name read, kept from one message to the next: a stream names the same
    /// robot in each, which is then compared, not checked as UTF-8 and copied again.
    robot: String,
    /// Whether this message named its robot (else the name is empty, as prost leaves it).
    has_robot: bool,
    q: Vec<f64>,
    /// The obstacles converted as they were decoded, up to the first the conversion refused:
    /// the first `converted`; those after are a message before's, kept to be overwritten
    /// (dropping them all at every message cost more than the rest of its clearing).
    obstacles: Vec<Obstacle>,
    /// How many of `obstacles` are this message's.
    converted: usize,
    /// How many `obstacles` the message holds.
    obstacle_count: usize,
    /// The conversion's refusal of the first bad obstacle, held back until the step's checks
    /// reach the obstacles (after those of `q`, `task` and `params`, as for prost's message).
    obstacle_refusal: Option<Error>,
    task: Option<TaskFields>,
    params: Option<pb::Params>,
    base_pose: Option<PoseFields>,
    joint_velocity_limits: Vec<f64>,
}

impl StepFields {
    fn clear(&mut self) {
        self.sequence = 0;
        self.has_request = false;
        self.has_robot = false;
        self.q.clear();
        self.converted = 0;
        self.obstacle_count = 0;
        // Tested first: setting it drops the old value, a call even when there is none.
        if self.obstacle_refusal.is_some() {
            self.obstacle_refusal = None;
        }
        self.task = None;
        self.params = None;
        self.base_pose = None;
        self.joint_velocity_limits.clear();
    }

    /// Decodes a `ComputeJointVelocitiesRequest`, declining one of more than `max_obstacles`
    /// obstacles (prost's decoding then leads to the refusal).
    pub fn decode_request(&mut self, buf: &[u8], max_obstacles: usize) -> Taken {
        self.clear();
        self.merge_request(buf, max_obstacles)
    }

    /// Decodes a `StreamJointVelocitiesRequest`.
    pub fn decode_stream_message(&mut self, mut buf: &[u8], max_obstacles: usize) -> Taken {
        self.clear();
        while !buf.is_empty() {
            match key(&mut buf)? {
                (1, VARINT) => self.sequence = varint(&mut buf)?,
                (1, _) => return Err(Declined),
                (2, wire) => {
                    self.has_request = true;
                    self.merge_request(message(wire, &mut buf)?, max_obstacles)?;
                }
                (tag, wire) => skip(tag, wire, &mut buf)?,
            }
        }
        Ok(())
    }

    fn merge_request(&mut self, mut buf: &[u8], max_obstacles: usize) -> Taken {
        while !buf.is_empty() {
            match key(&mut buf)? {
                (1, wire) => {
                    let name = message(wire, &mut buf)?;
                    if name != self.robot.as_bytes() {
                        let name = std::str::from_utf8(name).map_err(|_| Declined)?;
                        self.robot.clear();
                        self.robot.push_str(name);
                    }
                    self.has_robot = true;
                }
                (2, wire) => doubles(wire, &mut buf, |v| {
                    self.q.push(v);
                    Ok(())
                })?,
                (3, wire) => {
                    if self.obstacle_count >= max_obstacles {
                        return Err(Declined);
                    }
                    self.obstacle(message(wire, &mut buf)?)?;
                }
                (4, wire) => self
                    .task
                    .get_or_insert_with(TaskFields::default)
                    .merge(message(wire, &mut buf)?)?,
                (5, wire) => merge_params(
                    self.params.get_or_insert_with(pb::Params::default),
                    message(wire, &mut buf)?,
                )?,
                (6, wire) => self
                    .base_pose
                    .get_or_insert_with(PoseFields::default)
                    .merge(message(wire, &mut buf)?)?,
                (7, wire) => doubles(wire, &mut buf, |v| {
                    self.joint_velocity_limits.push(v);
                    Ok(())
                })?,
                (tag, wire) => skip(tag, wire, &mut buf)?,
            }
        }
        Ok(())
    }

    /// `robot`.
    pub fn robot(&self) -> &str {
        if self.has_robot {
            &self.robot
        } else {
            ""
        }
    }

    /// `q`.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// The next obstacle: decoded, then converted by the conversion prost's messages go
    /// through (each occurrence of `obstacles` is a whole obstacle: prost appends one per
    /// occurrence). After a refusal the others are only decoded and counted: the first
    /// refusal is the one reported.
    #[inline(always)]
    fn obstacle(&mut self, bytes: &[u8]) -> Taken {
        let obstacle = match ObstacleFields::whole(bytes) {
            Some(whole) => whole,
            None => {
                let mut obstacle = ObstacleFields::default();
                obstacle.merge(bytes)?;
                obstacle
            }
        };
        let index = self.obstacle_count;
        self.obstacle_count += 1;
        if self.obstacle_refusal.is_none() {
            if self.converted == self.obstacles.len() {
                self.obstacles
                    .push(Obstacle::sphere(nalgebra::Point3::origin(), 0.0));
            }
            let slot = &mut self.obstacles[self.converted];
            match crate::convert::obstacle_into(index, obstacle.view(), slot) {
                Ok(()) => self.converted += 1,
                Err(refusal) => self.obstacle_refusal = Some(refusal),
            }
        }
        Ok(())
    }

    /// How many `obstacles` the message holds.
    pub fn obstacle_count(&self) -> usize {
        self.obstacle_count
    }

    /// `obstacles`, converted (`convert::obstacle_from_view`), or the refusal of the first
    /// that could not be.
    pub fn obstacles(&self) -> Result<&[Obstacle], Error> {
        match &self.obstacle_refusal {
            None => Ok(&self.obstacles[..self.converted]),
            Some(refusal) => Err(refusal.clone()),
        }
    }

    /// `task`, as the conversion takes it.
    pub fn task(&self) -> TaskView<'_> {
        self.task
            .as_ref()
            .map_or(TaskView::Missing, TaskFields::view)
    }

    /// `params`.
    pub fn params(&self) -> Option<&pb::Params> {
        self.params.as_ref()
    }

    /// The request as the service's step takes it.
    pub(crate) fn view(&self) -> crate::service::StepRequest<'_> {
        crate::service::StepRequest {
            robot: self.robot(),
            q: &self.q,
            obstacles: crate::service::Obstacles::Fields(self),
            task: self.task(),
            params: self.params.as_ref(),
            base_pose: self.base_pose.as_ref().map(PoseFields::view),
            joint_velocity_limits: &self.joint_velocity_limits,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Encoding

// The lengths of the nested messages are counted before they are written (a length prefixes
// each); `tests/fuzz.rs` checks the bytes against prost's, which would catch a wrong count.
// Every field number of the answer but the last (`end_effector_twist`, 16) is below 16, so its
// key is one byte. The answer is written into a slice of exactly its counted length, each field
// (key, length and values) into the next bytes of it as one fixed-size array where its size is
// fixed: one length check a field, where a `BufMut` checks and grows its buffer at every put.

/// Where the answer's bytes go: the next bytes of a slice as long as the counted answer. A
/// count that disagrees with the bytes (a bug in this module, never the input's) cannot panic
/// in a handler: a field that does not fit is left out and marks the writing `overrun`, and the
/// answer is then written by prost instead ([`put_counted`]).
struct Writer<'a> {
    rest: &'a mut [u8],
    overrun: bool,
}

impl<'a> Writer<'a> {
    fn new(answer: &'a mut [u8]) -> Self {
        Self {
            rest: answer,
            overrun: false,
        }
    }

    /// The next `N` bytes, or none (and the writing overrun) when fewer are left.
    #[inline(always)]
    fn take<const N: usize>(&mut self) -> Option<&'a mut [u8; N]> {
        match std::mem::take(&mut self.rest).split_first_chunk_mut::<N>() {
            Some((head, rest)) => {
                self.rest = rest;
                Some(head)
            }
            None => {
                self.overrun = true;
                None
            }
        }
    }

    #[inline(always)]
    fn put_slice(&mut self, bytes: &[u8]) {
        match std::mem::take(&mut self.rest).split_at_mut_checked(bytes.len()) {
            Some((head, rest)) => {
                head.copy_from_slice(bytes);
                self.rest = rest;
            }
            None => self.overrun = true,
        }
    }

    /// Whether exactly the counted bytes were written.
    fn filled(&self) -> bool {
        !self.overrun && self.rest.is_empty()
    }

    #[inline(always)]
    fn put_u8(&mut self, byte: u8) {
        if let Some([free]) = self.take::<1>() {
            *free = byte;
        }
    }

    /// A varint: one byte below 128 (every key and most lengths here), two below 16384 (an
    /// active point's length, the answer's), else prost's loop.
    #[inline(always)]
    fn put_varint_raw(&mut self, value: u64) {
        if value < 0x80 {
            self.put_u8(value as u8);
        } else if value < 0x4000 {
            if let Some(bytes) = self.take::<2>() {
                *bytes = [value as u8 | 0x80, (value >> 7) as u8];
            }
        } else {
            let mut bytes = [0u8; 10];
            let len = {
                let mut free = &mut bytes[..];
                encode_varint(value, &mut free);
                10 - free.len()
            };
            self.put_slice(&bytes[..len]);
        }
    }
}

/// `N` doubles, little-endian, into `bytes` (8 `N` long).
#[inline(always)]
fn put_values<const N: usize>(bytes: &mut [u8], values: [f64; N]) {
    for (chunk, v) in bytes.chunks_exact_mut(8).zip(values) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
}

/// A key of field `tag` (below 16: one byte) and wire type `wire`.
#[inline(always)]
const fn key_byte(tag: u8, wire: u64) -> u8 {
    debug_assert!(tag < 16);
    (tag << 3) | wire as u8
}

/// The bytes of a varint: one below 128 (most values here), two below 16384 (an active point's
/// length, the answer's) without prost's arithmetic.
#[inline(always)]
fn varint_bytes(value: u64) -> usize {
    if value < 0x80 {
        1
    } else if value < 0x4000 {
        2
    } else {
        encoded_len_varint(value)
    }
}

#[inline(always)]
fn doubles_len(count: usize) -> usize {
    if count == 0 {
        0
    } else {
        1 + varint_bytes(8 * count as u64) + 8 * count
    }
}

#[inline(always)]
fn double_len(value: f64) -> usize {
    if value != 0.0 {
        9
    } else {
        0
    }
}

#[inline(always)]
fn varint_len(value: u64) -> usize {
    if value != 0 {
        1 + varint_bytes(value)
    } else {
        0
    }
}

#[inline(always)]
fn message_len(len: usize) -> usize {
    1 + varint_bytes(len as u64) + len
}

/// A packed `repeated double` of any length, left out when empty.
#[inline(always)]
fn put_doubles(w: &mut Writer<'_>, tag: u8, values: &[f64]) {
    if values.is_empty() {
        return;
    }
    w.put_u8(key_byte(tag, DELIMITED));
    w.put_varint_raw(8 * values.len() as u64);
    for v in values {
        if let Some(bytes) = w.take::<8>() {
            *bytes = v.to_le_bytes();
        }
    }
}

/// A packed 3-vector: key, length and values (26 bytes).
const VECTOR3_LEN: usize = 26;

#[inline(always)]
fn put_vector3_into(bytes: &mut [u8; VECTOR3_LEN], tag: u8, v: &nalgebra::Vector3<f64>) {
    bytes[0] = key_byte(tag, DELIMITED);
    bytes[1] = 24;
    put_values(&mut bytes[2..], [v.x, v.y, v.z]);
}

#[inline(always)]
fn put_vector3(w: &mut Writer<'_>, tag: u8, v: &nalgebra::Vector3<f64>) {
    if let Some(bytes) = w.take() {
        put_vector3_into(bytes, tag, v);
    }
}

/// A `double`, left out when zero (as prost does: `!= 0.0`, so -0.0 too).
#[inline(always)]
fn put_double(w: &mut Writer<'_>, tag: u8, value: f64) {
    if value != 0.0 {
        if let Some(bytes) = w.take::<9>() {
            bytes[0] = key_byte(tag, FIXED64);
            bytes[1..].copy_from_slice(&value.to_le_bytes());
        }
    }
}

/// An unsigned varint field, left out when zero.
#[inline(always)]
fn put_varint(w: &mut Writer<'_>, tag: u8, value: u64) {
    if value != 0 {
        w.put_u8(key_byte(tag, VARINT));
        w.put_varint_raw(value);
    }
}

#[inline(always)]
fn put_message_key(w: &mut Writer<'_>, tag: u8, len: usize) {
    w.put_u8(key_byte(tag, DELIMITED));
    w.put_varint_raw(len as u64);
}

/// `Pose`: a 3-vector and a quaternion, always both.
const POSE_LEN: usize = 26 + 34;

#[inline(always)]
fn put_pose(w: &mut Writer<'_>, pose: &Isometry3<f64>) {
    let q = pose.rotation.quaternion();
    let Some(bytes) = w.take::<POSE_LEN>() else {
        return;
    };
    let (position, orientation) = bytes.split_at_mut(VECTOR3_LEN);
    position[0] = key_byte(1, DELIMITED);
    position[1] = 24;
    put_values(&mut position[2..], pose.translation.vector.into());
    orientation[0] = key_byte(2, DELIMITED);
    orientation[1] = 32;
    put_values(&mut orientation[2..], [q.i, q.j, q.k, q.w]);
}

#[inline(always)]
fn link_name<'m>(p: &Proximity, model: &'m RobotModel) -> &'m str {
    model.links.get(p.link).map_or("", |l| l.name.as_str())
}

/// Three packed 3-vectors: the proximity's points and normal, or nothing else of it.
const PROXIMITY_VECTORS_LEN: usize = 3 * VECTOR3_LEN;

#[inline(always)]
fn proximity_len(p: &Proximity, model: &RobotModel) -> usize {
    let name = link_name(p, model).len();
    varint_len(u64::from(p.link as u32))
        + if name == 0 { 0 } else { message_len(name) }
        + varint_len(u64::from(p.obstacle as u32))
        + double_len(p.distance)
        + PROXIMITY_VECTORS_LEN
}

#[inline(always)]
fn put_proximity(w: &mut Writer<'_>, p: &Proximity, model: &RobotModel) {
    put_varint(w, 1, u64::from(p.link as u32));
    let name = link_name(p, model);
    if !name.is_empty() {
        put_message_key(w, 2, name.len());
        w.put_slice(name.as_bytes());
    }
    put_varint(w, 3, u64::from(p.obstacle as u32));
    put_double(w, 4, p.distance);
    put_vector3(w, 5, &p.point_on_link.coords);
    put_vector3(w, 6, &p.point_on_obstacle.coords);
    put_vector3(w, 7, &p.normal);
}

/// An active point's length from its proximity's.
#[inline(always)]
fn active_point_len(a: &ActivePoint, proximity_len: usize) -> usize {
    message_len(proximity_len) + VECTOR3_LEN + double_len(a.weight)
}

#[inline(always)]
fn put_active_point(w: &mut Writer<'_>, a: &ActivePoint, proximity_len: usize, model: &RobotModel) {
    put_message_key(w, 1, proximity_len);
    put_proximity(w, &a.proximity, model);
    put_vector3(w, 2, &a.desired_velocity);
    put_double(w, 3, a.weight);
}

fn status_number(status: StepStatus) -> u64 {
    let status = match status {
        StepStatus::Tracking => pb::StepStatus::Tracking,
        StepStatus::Avoiding => pb::StepStatus::Avoiding,
        StepStatus::TaskSuspended => pb::StepStatus::TaskSuspended,
        StepStatus::Stuck => pb::StepStatus::Stuck,
        StepStatus::Infeasible => pb::StepStatus::Infeasible,
    };
    status as i32 as u64
}

fn twist_values(out: &StepOutput) -> [f64; 6] {
    let t = &out.end_effector_twist;
    [
        t.linear.x,
        t.linear.y,
        t.linear.z,
        t.angular.x,
        t.angular.y,
        t.angular.z,
    ]
}

/// How many active points keep the length of their proximity from the answer's counting to its
/// writing; past them a length is counted again where it is written.
const KEPT_PROXIMITY_LENS: usize = 16;

/// The lengths an answer's writing needs, counted once.
struct ResponseLengths {
    /// The whole answer's.
    response: usize,
    /// The first active points' proximities'.
    proximities: [usize; KEPT_PROXIMITY_LENS],
}

impl ResponseLengths {
    /// The length of active point `i`'s proximity `p`.
    #[inline(always)]
    fn proximity(&self, i: usize, p: &Proximity, model: &RobotModel) -> usize {
        self.proximities
            .get(i)
            .copied()
            .unwrap_or_else(|| proximity_len(p, model))
    }
}

/// The encoded length of `put_step_response`'s fields, and the proximities' lengths it counted.
fn count_step_response(out: &StepOutput, model: &RobotModel) -> ResponseLengths {
    let mut proximities = [0; KEPT_PROXIMITY_LENS];
    let mut active_points = 0;
    for (i, a) in out.active_points.iter().enumerate() {
        let len = proximity_len(&a.proximity, model);
        if let Some(kept) = proximities.get_mut(i) {
            *kept = len;
        }
        active_points += message_len(active_point_len(a, len));
    }
    let response = doubles_len(out.qdot.len())
        + varint_len(status_number(out.status))
        + out
            .min_distance
            .as_ref()
            .map_or(0, |p| message_len(proximity_len(p, model)))
        + active_points
        + 26
        + double_len(out.task_residual)
        + double_len(out.velocity_scale)
        + varint_len(u64::from(out.position_limited))
        + double_len(out.task_damping)
        + double_len(out.avoidance_damping)
        + double_len(out.escape_weight)
        + varint_len(u64::from(out.safety_active))
        + double_len(out.constraint_violation)
        + 26
        + message_len(POSE_LEN)
        + TWIST_LEN;
    ResponseLengths {
        response,
        proximities,
    }
}

/// The encoded length of `put_step_response`'s fields.
pub fn step_response_len(out: &StepOutput, model: &RobotModel) -> usize {
    count_step_response(out, model).response
}

/// The fields of `ComputeJointVelocitiesResponse` for `out`, in number order, with the lengths
/// `count_step_response` counted. Inlined where its writer is made, so that the writer's
/// cursor stays in registers.
#[inline(always)]
fn put_step_response(
    w: &mut Writer<'_>,
    out: &StepOutput,
    model: &RobotModel,
    lengths: &ResponseLengths,
) {
    put_doubles(w, 1, &out.qdot);
    put_varint(w, 2, status_number(out.status));
    if let Some(p) = &out.min_distance {
        put_message_key(w, 3, proximity_len(p, model));
        put_proximity(w, p, model);
    }
    for (i, a) in out.active_points.iter().enumerate() {
        let proximity_len = lengths.proximity(i, &a.proximity, model);
        put_message_key(w, 4, active_point_len(a, proximity_len));
        put_active_point(w, a, proximity_len, model);
    }
    put_vector3(w, 5, &out.end_effector_velocity);
    put_double(w, 6, out.task_residual);
    put_double(w, 7, out.velocity_scale);
    put_varint(w, 8, u64::from(out.position_limited));
    put_double(w, 9, out.task_damping);
    put_double(w, 10, out.avoidance_damping);
    put_double(w, 11, out.escape_weight);
    put_varint(w, 12, u64::from(out.safety_active));
    put_double(w, 13, out.constraint_violation);
    put_vector3(w, 14, &out.end_effector_angular_velocity);
    put_message_key(w, 15, POSE_LEN);
    put_pose(w, &out.end_effector_pose);
    put_twist(w, out);
}

/// `end_effector_twist` (field 16, a two-byte key): six packed values.
const TWIST_LEN: usize = 2 + 1 + 48;

#[inline(always)]
fn put_twist(w: &mut Writer<'_>, out: &StepOutput) {
    let Some(bytes) = w.take::<TWIST_LEN>() else {
        return;
    };
    bytes[..3].copy_from_slice(&[0x82, 0x01, 48]);
    put_values(&mut bytes[3..], twist_values(out));
}

thread_local! {
    /// The answer being written, its buffer kept by each thread from one answer to the next
    /// (as long as the longest answer the thread wrote: within the message limit).
    static ANSWER: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Writes an answer of `len` bytes with `write` into this thread's kept buffer, then puts it
/// into `buf` whole (the transport's buffer grows once, and no field checks its room). Returns
/// false, having put nothing, when the bytes written were not exactly `len`.
#[inline(always)]
fn put_counted(buf: &mut impl BufMut, len: usize, write: impl FnOnce(&mut Writer<'_>)) -> bool {
    ANSWER.with_borrow_mut(|answer| {
        // Every byte of it is written before it is put: only a longer answer than any before
        // needs the buffer to grow (and fills it).
        if answer.len() < len {
            answer.resize(len, 0);
        }
        let answer = &mut answer[..len];
        let mut w = Writer::new(answer);
        write(&mut w);
        let filled = w.filled();
        if filled {
            buf.put_slice(answer);
        }
        filled
    })
}

/// Answers whose counted length disagreed with the bytes written, since the process started.
static MISCOUNTED: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// How many answers were written by prost because the hand encoder's count of their length
/// disagreed with its bytes (a bug in this module: 0 unless one is found).
pub fn miscounted_answers() -> u64 {
    MISCOUNTED.load(std::sync::atomic::Ordering::Relaxed)
}

/// Counts and logs a miscounted answer, about to be written by prost instead.
#[cold]
fn miscounted(counted: usize) {
    MISCOUNTED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    tracing::error!(
        counted,
        "the hand encoder's length of an answer disagreed with its bytes; written by prost"
    );
}

/// The message the hand encoder writes for `out`, built for prost.
fn response_message(out: &StepOutput, model: &RobotModel) -> pb::ComputeJointVelocitiesResponse {
    crate::convert::step_output_to_proto(out.clone(), model)
}

/// Encodes the `ComputeJointVelocitiesResponse` of `out` into `buf`: the bytes prost writes for
/// `convert::step_output_to_proto(out, model)`.
pub fn encode_step_response(out: &StepOutput, model: &RobotModel, buf: &mut impl BufMut) {
    StepResponse::new(out, model).encode(buf);
}

/// The `ComputeJointVelocitiesResponse` of a step's output, its length counted once (for the
/// transport's buffer, and for a stream answer's length prefix).
pub struct StepResponse<'a> {
    output: &'a StepOutput,
    model: &'a RobotModel,
    lengths: ResponseLengths,
}

impl<'a> StepResponse<'a> {
    /// The answer with `output` of a robot `model`.
    pub fn new(output: &'a StepOutput, model: &'a RobotModel) -> Self {
        Self {
            output,
            model,
            lengths: count_step_response(output, model),
        }
    }

    /// Its encoded length, bytes.
    pub fn encoded_len(&self) -> usize {
        self.lengths.response
    }

    /// Writes its bytes: what prost writes for `convert::step_output_to_proto(output, model)`.
    pub fn encode(&self, buf: &mut impl BufMut) {
        if !put_counted(buf, self.encoded_len(), |w| self.write(w)) {
            miscounted(self.encoded_len());
            // Into a growable buffer (the transport's): it cannot run out of room.
            let _ = prost::Message::encode(&response_message(self.output, self.model), buf);
        }
    }

    #[inline(always)]
    fn write(&self, w: &mut Writer<'_>) {
        put_step_response(w, self.output, self.model, &self.lengths);
    }
}

/// The `StreamJointVelocitiesResponse` answering message `sequence` with a step's output.
pub struct StreamResponse<'a> {
    sequence: u64,
    response: StepResponse<'a>,
}

impl<'a> StreamResponse<'a> {
    /// The answer to message `sequence` with `output` of a robot `model`.
    pub fn new(sequence: u64, output: &'a StepOutput, model: &'a RobotModel) -> Self {
        Self {
            sequence,
            response: StepResponse::new(output, model),
        }
    }

    /// Its encoded length, bytes.
    pub fn encoded_len(&self) -> usize {
        varint_len(self.sequence) + message_len(self.response.encoded_len())
    }

    /// Writes its bytes: what prost writes for the message with
    /// `convert::step_output_to_proto(output, model)` as its `response`.
    pub fn encode(&self, buf: &mut impl BufMut) {
        let filled = put_counted(buf, self.encoded_len(), |w| {
            put_varint(w, 1, self.sequence);
            put_message_key(w, 2, self.response.encoded_len());
            self.response.write(w);
        });
        if !filled {
            miscounted(self.encoded_len());
            let message = pb::StreamJointVelocitiesResponse {
                sequence: self.sequence,
                result: Some(pb::stream_joint_velocities_response::Result::Response(
                    response_message(self.response.output, self.response.model),
                )),
            };
            // Into a growable buffer (the transport's): it cannot run out of room.
            let _ = prost::Message::encode(&message, buf);
        }
    }
}

/// Encodes the `StreamJointVelocitiesResponse` answering message `sequence` with `out`.
pub fn encode_stream_response(
    sequence: u64,
    out: &StepOutput,
    model: &RobotModel,
    buf: &mut impl BufMut,
) {
    StreamResponse::new(sequence, out, model).encode(buf);
}

#[cfg(test)]
mod tests {
    use super::*;
    use linkavoid::Twist;
    use nalgebra::{Point3, Unit, Vector3};
    use prost::Message;

    fn proximity(link: usize, obstacle: usize, distance: f64) -> Proximity {
        Proximity {
            link,
            obstacle,
            distance,
            point_on_link: Point3::new(0.1, -0.0, 3.0),
            point_on_obstacle: Point3::origin(),
            normal: Unit::new_normalize(Vector3::new(0.0, 1.0, 1.0)),
        }
    }

    /// The edges the fuzz test's steps rarely reach: varints of two bytes and more (a sequence
    /// near `u64::MAX`, indices past 127, a `qdot` of more than 127 bytes), a link index past
    /// the model's links (no name), values of zero and -0.0 (left out), an empty `qdot`.
    /// An output with every kind of field set, at the encoder's edges.
    fn edge_output() -> StepOutput {
        StepOutput {
            qdot: (0..20).map(|i| f64::from(i) - 3.5).collect(),
            status: StepStatus::Infeasible,
            min_distance: Some(proximity(300, 200, -0.0)),
            active_points: vec![
                ActivePoint {
                    proximity: proximity(2, 0, 0.25),
                    desired_velocity: Vector3::new(1.0, 0.0, -2.0),
                    weight: 0.0,
                },
                ActivePoint {
                    proximity: proximity(0, 129, -1e-3),
                    desired_velocity: Vector3::zeros(),
                    weight: 0.5,
                },
            ],
            end_effector_velocity: Vector3::new(0.0, -0.0, 1.0),
            end_effector_angular_velocity: Vector3::zeros(),
            task_residual: -0.0,
            end_effector_pose: Isometry3::translation(0.5, 0.0, 1.0),
            end_effector_twist: Twist {
                linear: Vector3::zeros(),
                angular: Vector3::new(0.0, 0.0, 7.0),
            },
            velocity_scale: 1.0,
            position_limited: true,
            task_damping: 0.0,
            avoidance_damping: 1e-300,
            escape_weight: f64::MIN_POSITIVE,
            safety_active: true,
            constraint_violation: 2.0,
        }
    }

    #[test]
    fn the_answer_is_prost_s_bytes_at_the_edges() {
        let model = crate::iiwa14().expect("iiwa14");
        let mut out = edge_output();
        for sequence in [0, 1, 127, 128, 300, u64::MAX] {
            for qdot_len in [0, 7, 20] {
                out.qdot.truncate(qdot_len);
                let reference = pb::StreamJointVelocitiesResponse {
                    sequence,
                    result: Some(pb::stream_joint_velocities_response::Result::Response(
                        crate::convert::step_output_to_proto(out.clone(), &model),
                    )),
                }
                .encode_to_vec();
                let response = StreamResponse::new(sequence, &out, &model);
                let mut bytes = Vec::new();
                response.encode(&mut bytes);
                assert_eq!(bytes, reference, "sequence {sequence}, {qdot_len} joints");
                assert_eq!(response.encoded_len(), reference.len());
                let unary_reference =
                    crate::convert::step_output_to_proto(out.clone(), &model).encode_to_vec();
                let mut unary = Vec::new();
                encode_step_response(&out, &model, &mut unary);
                assert_eq!(unary, unary_reference);
                let unary_response = StepResponse::new(&out, &model);
                assert_eq!(unary_response.encoded_len(), unary_reference.len());
            }
        }
        // More active points than keep their proximity's length (counted again when written),
        // their lengths varied by link names of different lengths and indices past 127.
        let points = out.active_points.clone();
        out.active_points = (0..KEPT_PROXIMITY_LENS + 5)
            .map(|i| {
                let mut a = points[i % 2];
                a.proximity.link = i % (model.links.len() + 1);
                a.proximity.obstacle = 120 + i;
                a
            })
            .collect();
        let reference = pb::StreamJointVelocitiesResponse {
            sequence: 7,
            result: Some(pb::stream_joint_velocities_response::Result::Response(
                crate::convert::step_output_to_proto(out.clone(), &model),
            )),
        }
        .encode_to_vec();
        let response = StreamResponse::new(7, &out, &model);
        let mut bytes = Vec::new();
        response.encode(&mut bytes);
        assert_eq!(bytes, reference);
        assert_eq!(response.encoded_len(), reference.len());
    }

    /// A count that disagrees with the bytes (as a bug in the counting would make it: too
    /// short, so that a field does not fit, or too long, so that bytes are left) panicked in the
    /// handler (`expect` in the writer); now the answer is prost's bytes all the same, and the
    /// event is counted.
    #[test]
    fn a_miscounted_answer_is_written_by_prost_without_a_panic() {
        let model = crate::iiwa14().expect("iiwa14");
        let out = edge_output();
        let unary_reference =
            crate::convert::step_output_to_proto(out.clone(), &model).encode_to_vec();
        let stream_reference = pb::StreamJointVelocitiesResponse {
            sequence: 300,
            result: Some(pb::stream_joint_velocities_response::Result::Response(
                crate::convert::step_output_to_proto(out.clone(), &model),
            )),
        }
        .encode_to_vec();
        let counted = StepResponse::new(&out, &model).encoded_len();
        for wrong in [0, 1, counted - 1, counted + 1, counted + 100] {
            let before = miscounted_answers();
            let mut unary = StepResponse::new(&out, &model);
            unary.lengths.response = wrong;
            let mut bytes = vec![0xaa];
            unary.encode(&mut bytes);
            assert_eq!(bytes[1..], unary_reference[..], "unary, counted {wrong}");
            let mut stream = StreamResponse::new(300, &out, &model);
            stream.response.lengths.response = wrong;
            let mut bytes = Vec::new();
            stream.encode(&mut bytes);
            assert_eq!(bytes, stream_reference, "stream, counted {wrong}");
            // Other tests may count too (in parallel): at least these two.
            assert!(miscounted_answers() >= before + 2, "counted {wrong}");
        }
        // The right count is not a miscount: the hand encoder's bytes, none counted.
        let mut bytes = Vec::new();
        StepResponse::new(&out, &model).encode(&mut bytes);
        assert_eq!(bytes, unary_reference);
    }
}
