//! A message as its CDR bytes: what the session holds is published as it
//! is (after its 4-byte encapsulation header, which the DDS writes from the
//! representation identifier), and what a node publishes is taken as bytes
//! and decoded by the rig's own CDR reader, so a malformed sample is
//! counted by kind instead of failing inside the DDS.

use rustdds::no_key::{Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter};
use rustdds::RepresentationIdentifier;

/// A message's CDR body (little-endian), without the encapsulation header.
#[derive(Clone, Debug, PartialEq)]
pub struct Cdr(pub bytes::Bytes);

impl Cdr {
    /// From a payload as the session and [`crate::session::cdr`] hold it:
    /// the encapsulation header, then the body.
    pub fn from_payload(payload: &[u8]) -> Self {
        Self(bytes::Bytes::copy_from_slice(
            payload.get(4..).unwrap_or_default(),
        ))
    }

    /// The payload with its header, for the rig's CDR reader.
    pub fn payload(&self) -> Vec<u8> {
        let mut p = Vec::with_capacity(self.0.len() + 4);
        p.extend_from_slice(&crate::session::cdr::CDR_LE_HEADER);
        p.extend_from_slice(&self.0);
        p
    }
}

/// The adapter between [`Cdr`] and RustDDS's readers and writers.
pub struct Raw;

/// A sample in a representation other than little-endian plain CDR.
#[derive(Debug, thiserror::Error)]
#[error("representation {0:?}: only little-endian CDR is read")]
pub struct NotCdrLe(RepresentationIdentifier);

impl SerializerAdapter<Cdr> for Raw {
    type Error = NotCdrLe;
    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }
    fn to_bytes(value: &Cdr) -> Result<bytes::Bytes, NotCdrLe> {
        Ok(value.0.clone())
    }
}

const READS: [RepresentationIdentifier; 1] = [RepresentationIdentifier::CDR_LE];

impl DeserializerAdapter<Cdr> for Raw {
    type Error = NotCdrLe;
    type Decoded = Cdr;
    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &READS
    }
    fn transform_decoded(decoded: Cdr) -> Cdr {
        decoded
    }
}

#[derive(Clone, Copy)]
pub struct RawDecoder;

impl<'de> Decode<'de, Cdr> for RawDecoder {
    type Error = NotCdrLe;
    fn decode_bytes(
        self,
        input: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> Result<Cdr, NotCdrLe> {
        if encoding != RepresentationIdentifier::CDR_LE {
            return Err(NotCdrLe(encoding));
        }
        Ok(Cdr(bytes::Bytes::copy_from_slice(input)))
    }
}

impl DefaultDecoder<Cdr> for Raw {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}
