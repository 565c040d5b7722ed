//! `linkavoid.v1.Echo`: the no-op beside the step, to measure what gRPC itself costs for
//! messages of the step's size (benchmarking only, off unless enabled).
//!
//! A fair no-op does no more than the transport needs to carry the same bytes: with a fixed
//! answer ([`EchoService::with_response`], what `linkavoid-bench` uses) the request is never
//! decoded (only the stream message's `sequence` is read, skipping the request's bytes) and the
//! answer is encoded once, at start, and copied into each frame. Without one, the answer is
//! as many zeros as the request's `q`, so the request is decoded (with prost).

use std::convert::Infallible;
use std::task::{Context, Poll};

use bytes::{BufMut, Bytes};
use linkavoid_proto::v1 as pb;
use prost::Message;
use tokio_stream::StreamExt;
use tonic::body::Body;
use tonic::codec::EncodeBuf;
use tonic::codegen::{http, BoxFuture, Service};
use tonic::server::NamedService;
use tonic::Status;

const UNARY_PATH: &str = "/linkavoid.v1.Echo/ComputeJointVelocities";
const STREAM_PATH: &str = "/linkavoid.v1.Echo/StreamJointVelocities";

/// `linkavoid.v1.Echo`: answers without computing.
#[derive(Debug, Clone, Default)]
pub struct EchoService {
    /// The fixed answer, an encoded `ComputeJointVelocitiesResponse`; `None`: zeros for `q`.
    canned: Option<Bytes>,
}

impl EchoService {
    /// Answers every call with `response` (a benchmark passes a real step's answer, so that
    /// both directions carry messages of the step's size), encoded once here.
    pub fn with_response(response: pb::ComputeJointVelocitiesResponse) -> Self {
        Self {
            canned: Some(response.encode_to_vec().into()),
        }
    }

    /// The encoded answer to a request whose `q` has `q_len()` joints, asked only when there
    /// is no fixed answer (it decodes the request).
    fn answer(
        &self,
        q_len: impl FnOnce() -> Result<usize, prost::DecodeError>,
    ) -> Result<Bytes, Status> {
        match &self.canned {
            Some(canned) => Ok(canned.clone()),
            None => {
                let joints = q_len().map_err(|e| Status::invalid_argument(e.to_string()))?;
                Ok(pb::ComputeJointVelocitiesResponse {
                    qdot: vec![0.0; joints],
                    ..Default::default()
                }
                .encode_to_vec()
                .into())
            }
        }
    }

    /// The answer to one encoded `StreamJointVelocitiesRequest`.
    fn answer_stream_message(&self, message: &Bytes) -> Result<EchoAnswer, Status> {
        let response = self.answer(|| {
            pb::StreamJointVelocitiesRequest::decode(message.as_ref())
                .map(|m| m.request.map_or(0, |r| r.q.len()))
        })?;
        Ok(EchoAnswer {
            // Read without decoding the request, which it skips.
            sequence: Some(crate::codec::salvage_sequence(message)),
            response,
        })
    }
}

/// An encoded `ComputeJointVelocitiesResponse`, alone (unary) or inside a
/// `StreamJointVelocitiesResponse` with its `sequence`.
struct EchoAnswer {
    sequence: Option<u64>,
    response: Bytes,
}

impl EchoAnswer {
    /// Writes what prost writes for the message: field 1 unless zero, then field 2.
    fn encode(&self, dst: &mut impl BufMut) {
        use prost::encoding::{encode_key, encode_varint, WireType};
        if let Some(sequence) = self.sequence {
            if sequence != 0 {
                encode_key(1, WireType::Varint, dst);
                encode_varint(sequence, dst);
            }
            encode_key(2, WireType::LengthDelimited, dst);
            encode_varint(self.response.len() as u64, dst);
        }
        dst.put_slice(&self.response);
    }
}

impl crate::codec::Answer for EchoAnswer {
    fn encode(self, dst: &mut EncodeBuf<'_>) {
        EchoAnswer::encode(&self, dst);
    }
}

struct UnaryHandler(EchoService);

impl tonic::server::UnaryService<Bytes> for UnaryHandler {
    type Response = EchoAnswer;
    type Future = BoxFuture<tonic::Response<EchoAnswer>, Status>;

    fn call(&mut self, request: tonic::Request<Bytes>) -> Self::Future {
        let echo = self.0.clone();
        Box::pin(async move {
            let request = request.into_inner();
            let response = echo
                .answer(|| pb::ComputeJointVelocitiesRequest::decode(request).map(|r| r.q.len()))?;
            Ok(tonic::Response::new(EchoAnswer {
                sequence: None,
                response,
            }))
        })
    }
}

type AnswerStream =
    std::pin::Pin<Box<dyn tokio_stream::Stream<Item = Result<EchoAnswer, Status>> + Send>>;

struct StreamHandler(EchoService);

impl tonic::server::StreamingService<Bytes> for StreamHandler {
    type Response = EchoAnswer;
    type ResponseStream = AnswerStream;
    type Future = BoxFuture<tonic::Response<AnswerStream>, Status>;

    fn call(&mut self, request: tonic::Request<tonic::Streaming<Bytes>>) -> Self::Future {
        let echo = self.0.clone();
        Box::pin(async move {
            let answers = request.into_inner().map(move |message| {
                let message = message.map_err(crate::status::map_transport_status)?;
                echo.answer_stream_message(&message)
            });
            Ok(tonic::Response::new(Box::pin(answers) as AnswerStream))
        })
    }
}

/// The routes of `linkavoid.v1.Echo`, over the service's own codec (`crate::codec::BytesCodec`).
#[derive(Debug, Clone)]
pub(crate) struct EchoRoutes {
    pub(crate) echo: EchoService,
    pub(crate) max_message_bytes: usize,
}

impl NamedService for EchoRoutes {
    const NAME: &'static str = "linkavoid.v1.Echo";
}

impl Service<http::Request<Body>> for EchoRoutes {
    type Response = http::Response<Body>;
    type Error = Infallible;
    type Future = BoxFuture<Self::Response, Infallible>;

    fn poll_ready(&mut self, _cx: &mut Context<'_>) -> Poll<Result<(), Infallible>> {
        Poll::Ready(Ok(()))
    }

    fn call(&mut self, request: http::Request<Body>) -> Self::Future {
        let limit = self.max_message_bytes;
        let echo = self.echo.clone();
        Box::pin(async move {
            let mut grpc = tonic::server::Grpc::new(crate::codec::BytesCodec::<EchoAnswer>::new())
                .apply_max_message_size_config(Some(limit), Some(limit));
            Ok(match request.uri().path() {
                UNARY_PATH => grpc.unary(UnaryHandler(echo), request).await,
                STREAM_PATH => grpc.streaming(StreamHandler(echo), request).await,
                _ => Status::unimplemented("").into_http(),
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The stream's answers are prost's bytes for the message with the fixed answer inside,
    /// the request left undecoded (here: not even a valid one past its sequence).
    #[test]
    fn a_fixed_answer_is_written_as_prost_would_write_it() {
        let response = pb::ComputeJointVelocitiesResponse {
            qdot: vec![0.5, -1.0, 2.0],
            ..Default::default()
        };
        let echo = EchoService::with_response(response.clone());
        for sequence in [0, 1, 300, u64::MAX] {
            let mut request = pb::StreamJointVelocitiesRequest {
                sequence,
                request: None,
            }
            .encode_to_vec();
            request.extend_from_slice(&[0x12, 0x7f]);
            let mut written = Vec::new();
            echo.answer_stream_message(&request.into())
                .expect("answered without decoding")
                .encode(&mut written);
            let expected = pb::StreamJointVelocitiesResponse {
                sequence,
                result: Some(pb::stream_joint_velocities_response::Result::Response(
                    response.clone(),
                )),
            };
            assert_eq!(written, expected.encode_to_vec(), "sequence {sequence}");
        }
    }
}
