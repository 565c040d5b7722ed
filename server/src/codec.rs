//! The service's own codec ([`BytesCodec`]) for the step and the stream: each payload is handed
//! on as its bytes and decoded by the handler, so that a message that does not decode is answered
//! with its error and the stream goes on (tonic's protobuf codec would end the stream with
//! `INTERNAL`): what does not decode becomes an [`Inbound::Undecodable`] the handler answers like
//! any refused request. The no-op (`crate::echo`) goes through the same codec.
//!
//! [`AvoidanceRoutes`] serves `linkavoid.v1.LinkAvoidance`: these two methods through it, every
//! other through the generated server.

use std::convert::Infallible;
use std::task::{Context, Poll};

use bytes::Buf;
use linkavoid_proto::v1 as pb;
use linkavoid_proto::v1::link_avoidance_server::LinkAvoidanceServer;
use prost::Message;
use tonic::body::Body;
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::codegen::{http, BoxFuture, Service};
use tonic::server::NamedService;
use tonic::Status;

use crate::service::{LinkAvoidanceService, Outbound};

/// The methods this module serves itself.
pub(crate) const STREAM_PATH: &str = "/linkavoid.v1.LinkAvoidance/StreamJointVelocities";
const STEP_PATH: &str = "/linkavoid.v1.LinkAvoidance/ComputeJointVelocities";

/// One message of the inbound stream.
#[derive(Debug)]
#[expect(
    clippy::large_enum_variant,
    reason = "nearly every message decodes; boxing it would allocate once per message"
)]
pub(crate) enum Inbound {
    /// A payload as it came: the handler decodes it (`crate::wire`, else prost) into buffers
    /// it keeps from one message to the next.
    Bytes(bytes::Bytes),
    /// A message that decoded.
    Message(pb::StreamJointVelocitiesRequest),
    /// A message that did not; `sequence` is its sequence number if one could be read before
    /// the damage (else 0).
    Undecodable { sequence: u64, reason: String },
}

/// Decodes a `StreamJointVelocitiesRequest` payload with prost; what does not decode is an
/// [`Inbound::Undecodable`] carrying prost's reason as the unary call gives it (prost's text
/// starts with "failed to decode Protobuf message: " itself).
pub(crate) fn decode_with_prost(bytes: &[u8]) -> Inbound {
    match pb::StreamJointVelocitiesRequest::decode(bytes) {
        Ok(message) => Inbound::Message(message),
        Err(e) => Inbound::Undecodable {
            sequence: salvage_sequence(bytes),
            reason: e.to_string(),
        },
    }
}

/// A buffer that can make room ahead of a write: tonic's, or a `Vec` in tests.
pub(crate) trait Reserve: bytes::BufMut {
    fn reserve(&mut self, additional: usize);
}

impl Reserve for EncodeBuf<'_> {
    fn reserve(&mut self, additional: usize) {
        EncodeBuf::reserve(self, additional);
    }
}

impl Reserve for Vec<u8> {
    fn reserve(&mut self, additional: usize) {
        Vec::reserve(self, additional);
    }
}

/// An answer whose length is known before it is written.
trait KnownLength {
    fn encoded_len(&self) -> usize;
    fn encode(&self, dst: &mut impl bytes::BufMut);
}

/// The one rule for every answer of the step's codecs (unary and stream, by prost or by hand):
/// its room is reserved first, so the transport's buffer grows once, not field by field.
fn put_answer(answer: &impl KnownLength, dst: &mut impl Reserve) {
    dst.reserve(answer.encoded_len());
    answer.encode(dst);
}

/// A prost message.
struct ProstAnswer<'a, M>(&'a M);

impl<M: Message> KnownLength for ProstAnswer<'_, M> {
    fn encoded_len(&self) -> usize {
        self.0.encoded_len()
    }

    fn encode(&self, dst: &mut impl bytes::BufMut) {
        // Writing into a growable buffer cannot run out of room.
        let _ = self.0.encode(dst);
    }
}

impl KnownLength for crate::wire::StepResponse<'_> {
    fn encoded_len(&self) -> usize {
        self.encoded_len()
    }

    fn encode(&self, dst: &mut impl bytes::BufMut) {
        self.encode(dst);
    }
}

impl KnownLength for crate::wire::StreamResponse<'_> {
    fn encoded_len(&self) -> usize {
        self.encoded_len()
    }

    fn encode(&self, dst: &mut impl bytes::BufMut) {
        self.encode(dst);
    }
}

/// Encodes one stream answer: a message with prost, a step's output by hand (`crate::wire`),
/// which writes the same bytes without building the message.
pub(crate) fn encode_outbound(item: Outbound, dst: &mut impl Reserve) {
    match item {
        Outbound::Message(message) => put_answer(&ProstAnswer(&message), dst),
        Outbound::Step {
            sequence,
            output,
            robot,
        } => {
            put_answer(
                &crate::wire::StreamResponse::new(sequence, &output, &robot.model),
                dst,
            );
            crate::service::keep_output(output);
        }
    }
}

/// The last `sequence` (field 1, varint) of the top-level fields that can be read before the
/// first damaged one; 0 if none.
pub(crate) fn salvage_sequence(mut bytes: &[u8]) -> u64 {
    use prost::encoding::decode_varint;
    let mut sequence = 0;
    while !bytes.is_empty() {
        let Ok(key) = decode_varint(&mut bytes) else {
            break;
        };
        let skip = match (key >> 3, key & 7) {
            (1, 0) => match decode_varint(&mut bytes) {
                Ok(value) => {
                    sequence = value;
                    0
                }
                Err(_) => break,
            },
            (_, 0) => match decode_varint(&mut bytes) {
                Ok(_) => 0,
                Err(_) => break,
            },
            (_, 1) => 8,
            (_, 5) => 4,
            (_, 2) => match decode_varint(&mut bytes) {
                Ok(len) => len,
                Err(_) => break,
            },
            _ => break,
        };
        match usize::try_from(skip) {
            Ok(skip) if skip <= bytes.len() => bytes = &bytes[skip..],
            _ => break,
        }
    }
    sequence
}

/// An answer [`BytesCodec`] writes.
pub(crate) trait Answer: Send + 'static {
    fn encode(self, dst: &mut EncodeBuf<'_>);
}

impl Answer for Outbound {
    fn encode(self, dst: &mut EncodeBuf<'_>) {
        encode_outbound(self, dst);
    }
}

impl Answer for StepAnswer {
    fn encode(self, dst: &mut EncodeBuf<'_>) {
        encode_step_answer(self, dst);
    }
}

/// The codec of every route served by hand (the step, the stream, the no-op): each request
/// handed on as its bytes, which its handler decodes (so that bytes that do not decode are the
/// handler's to answer, never a transport error), each answer written as its [`Answer`] says.
/// Framing errors still end a stream, there being no next message.
pub(crate) struct BytesCodec<A>(std::marker::PhantomData<fn() -> A>);

impl<A> BytesCodec<A> {
    pub(crate) fn new() -> Self {
        Self(std::marker::PhantomData)
    }
}

impl<A> Clone for BytesCodec<A> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<A> Copy for BytesCodec<A> {}

impl<A: Answer> Codec for BytesCodec<A> {
    type Encode = A;
    type Decode = bytes::Bytes;
    type Encoder = Self;
    type Decoder = Self;

    fn encoder(&mut self) -> Self::Encoder {
        *self
    }

    fn decoder(&mut self) -> Self::Decoder {
        *self
    }
}

impl<A: Answer> Encoder for BytesCodec<A> {
    type Item = A;
    type Error = Status;

    fn encode(&mut self, item: A, dst: &mut EncodeBuf<'_>) -> Result<(), Status> {
        item.encode(dst);
        Ok(())
    }
}

impl<A: Answer> Decoder for BytesCodec<A> {
    type Item = bytes::Bytes;
    type Error = Status;

    fn decode(&mut self, src: &mut DecodeBuf<'_>) -> Result<Option<bytes::Bytes>, Status> {
        Ok(Some(src.copy_to_bytes(src.remaining())))
    }
}

/// The generated handler's shape for the stream, over the messages' bytes.
struct StreamHandler(LinkAvoidanceService);

impl tonic::server::StreamingService<bytes::Bytes> for StreamHandler {
    type Response = Outbound;
    type ResponseStream = crate::service::OutboundStream;
    type Future = BoxFuture<tonic::Response<Self::ResponseStream>, Status>;

    fn call(&mut self, request: tonic::Request<tonic::Streaming<bytes::Bytes>>) -> Self::Future {
        let service = self.0.clone();
        Box::pin(async move { service.stream(request) })
    }
}

/// The answer of `ComputeJointVelocities`: a message, or a step's output encoded by hand.
pub(crate) enum StepAnswer {
    Message(pb::ComputeJointVelocitiesResponse),
    Step {
        output: linkavoid::StepOutput,
        robot: std::sync::Arc<crate::RobotEntry>,
    },
}

/// Encodes a [`StepAnswer`]: a message with prost, a step's output by hand, the same bytes.
pub(crate) fn encode_step_answer(item: StepAnswer, dst: &mut impl Reserve) {
    match item {
        StepAnswer::Message(message) => put_answer(&ProstAnswer(&message), dst),
        StepAnswer::Step { output, robot } => {
            put_answer(&crate::wire::StepResponse::new(&output, &robot.model), dst);
            crate::service::keep_output(output);
        }
    }
}

struct StepHandler(LinkAvoidanceService);

impl tonic::server::UnaryService<bytes::Bytes> for StepHandler {
    type Response = StepAnswer;
    type Future = BoxFuture<tonic::Response<StepAnswer>, Status>;

    fn call(&mut self, request: tonic::Request<bytes::Bytes>) -> Self::Future {
        let service = self.0.clone();
        Box::pin(async move { service.compute_payload(request) })
    }
}

/// `linkavoid.v1.LinkAvoidance`: the step and the stream through their own codecs, the rest
/// generated.
#[derive(Debug, Clone)]
pub(crate) struct AvoidanceRoutes {
    pub(crate) generated: LinkAvoidanceServer<LinkAvoidanceService>,
    pub(crate) service: LinkAvoidanceService,
    pub(crate) max_message_bytes: usize,
}

impl NamedService for AvoidanceRoutes {
    const NAME: &'static str = <LinkAvoidanceServer<LinkAvoidanceService> as NamedService>::NAME;
}

impl Service<http::Request<Body>> for AvoidanceRoutes {
    type Response = http::Response<Body>;
    type Error = Infallible;
    type Future = BoxFuture<Self::Response, Infallible>;

    fn poll_ready(&mut self, _cx: &mut Context<'_>) -> Poll<Result<(), Infallible>> {
        Poll::Ready(Ok(()))
    }

    fn call(&mut self, request: http::Request<Body>) -> Self::Future {
        let limit = self.max_message_bytes;
        if request.uri().path() == STEP_PATH {
            let handler = StepHandler(self.service.clone());
            return Box::pin(async move {
                let mut grpc = tonic::server::Grpc::new(BytesCodec::<StepAnswer>::new())
                    .apply_max_message_size_config(Some(limit), Some(limit));
                Ok(grpc.unary(handler, request).await)
            });
        }
        if request.uri().path() != STREAM_PATH {
            return Box::pin(self.generated.call(request));
        }
        let handler = StreamHandler(self.service.clone());
        Box::pin(async move {
            let mut grpc = tonic::server::Grpc::new(BytesCodec::<Outbound>::new())
                .apply_max_message_size_config(Some(limit), Some(limit));
            Ok(grpc.streaming(handler, request).await)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sequence_is_salvaged_from_before_the_damage() {
        assert_eq!(salvage_sequence(&[0x08, 0x07, 0x0f, 0x00]), 7);
        assert_eq!(salvage_sequence(&[0x0f, 0x08, 0x07]), 0);
        // A length-delimited field skipped whole, then the sequence, then a bad length.
        assert_eq!(
            salvage_sequence(&[0x12, 0x01, 0x00, 0x08, 0x2a, 0x12, 0x7f]),
            42
        );
        assert_eq!(salvage_sequence(&[0x08, 0xff]), 0);
    }
}
