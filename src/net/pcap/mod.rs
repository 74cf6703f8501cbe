//! `frames.pcap`: the frames a model put on air, as a pcap file with radiotap headers that
//! Wireshark and tshark open directly, and a small reader for round-trip tests.
//!
//! # File layout (all integers little-endian)
//! - Global header, 24 bytes (pcap format, <https://www.tcpdump.org/manpages/pcap-savefile.5.html>,
//!   IETF draft-ietf-opsawg-pcap): magic `0xa1b23c4d` (nanosecond timestamps, so simulated
//!   instants are exact), version 2.4, thiszone 0, sigfigs 0, snaplen 65535, link type 127
//!   (`LINKTYPE_IEEE802_11_RADIOTAP`, <https://www.tcpdump.org/linktypes.html>).
//! - Per frame: a 16-byte record header (ts_sec, ts_nsec = [`FrameRecord::start`], the first
//!   instant of the PLCP preamble; incl_len = orig_len = captured bytes), then
//!   - a 22-byte radiotap header ([`radiotap`]): TSFT, Flags (FCS at end, short preamble),
//!     Rate, Channel 1 (2412 MHz, CCK + 2 GHz);
//!   - the 802.11 MPDU ([`ieee80211`]) of exactly [`FrameRecord::mpdu_bytes`] bytes: MAC header,
//!     body, FCS (CRC-32, [`crc32`]).
//!
//! # Conventions
//! - **Addresses**: node `n` is `node_mac(n)`; [`default_node_mac`] gives the locally
//!   administered unicast address `02:00:NN:NN:NN:NN` (`n` big-endian, so node 5 is
//!   `02:00:00:00:00:05`). `rx = None` is the broadcast address `ff:ff:ff:ff:ff:ff`. Data frames
//!   are IBSS (ad-hoc) frames, To DS = From DS = 0, Address 3 = [`BSSID`] =
//!   `02:6b:61:69:72:6f` (locally administered, "\x02kairo"; IEEE 802.11-2016 11.1.4 has IBSS
//!   BSSIDs locally administered).
//! - **Data body**: `mpdu_bytes - 28` bytes: the LLC/SNAP header `aa aa 03 00 00 00 88 b5`
//!   (EtherType 0x88B5, IEEE 802 "Local Experimental EtherType 1") followed by zeros, since a
//!   network model carries no payload. Bodies shorter than 8 bytes are all zeros.
//! - **TSFT** follows radiotap's definition, the TSF (in us) "when the first bit of the MPDU
//!   arrived": `floor((start + PLCP) / 1 us)` with PLCP = 192 us (long) or 96 us (short
//!   preamble and header; IEEE 802.11-2016 16.2.2). In Wireshark set the preference
//!   `wlan_radio.tsf_at_end` to FALSE (its default TRUE assumes the TSF marks the end of the
//!   frame) so that `wlan_radio.start_tsf` equals `start` in us.
//! - **FCS**: always present and correct (the capture is taken at the transmitter); a frame the
//!   intended receiver did not decode ([`FrameRecord::received`] `== false`) is not marked.
//!
//! # Guarantees
//! [`write_pcap`] validates every record first and writes nothing if one is unrepresentable
//! (rate not a multiple of 500 kbit/s or above 127.5 Mbit/s, control frame with a length other
//! than its fixed one, data frame under 28 bytes, start beyond 2^32 s): it returns an
//! `InvalidInput` error naming the frame. [`read_pcap`] never panics on any input.
//!
//! ```
//! use kairos::net::pcap::{default_node_mac, read_pcap, write_pcap};
//! use kairos::net::{FrameKind, FrameRecord};
//! use kairos::time::SimTime;
//! let ack = FrameRecord {
//!     start: SimTime::from_nanos(1_000_000_007), end: SimTime::from_nanos(1_000_304_007),
//!     kind: FrameKind::Ack, tx: 1, rx: Some(0), rate_kbps: 1000, short_preamble: false,
//!     mpdu_bytes: 14, duration_us: 0, seq: 0, retry: false, packet: None, received: true,
//! };
//! let mut file = Vec::new();
//! write_pcap(&[ack], &default_node_mac, &mut file).unwrap();
//! assert_eq!(file.len(), 24 + 16 + 22 + 14);
//! let recs = read_pcap(&file).unwrap();
//! assert_eq!(recs[0].ts_ns, 1_000_000_007);
//! assert_eq!(recs[0].mac.ra, default_node_mac(0));
//! assert_eq!(recs[0].fcs_valid, Some(true));
//! ```

pub mod crc32;
pub mod ieee80211;
pub mod radiotap;

use std::io::{self, Write};

use crate::net::{FrameKind, FrameRecord, NodeId};
use crate::time::NANOS_PER_SEC;
use ieee80211::{MacAddr, MacError, MacFrame, MacHeaderRepr, header_len};
use radiotap::{
    CHANNEL_2GHZ, CHANNEL_CCK, Channel, FLAG_FCS_AT_END, FLAG_SHORT_PREAMBLE, RadiotapError,
    RadiotapPacket, RadiotapRepr,
};

/// pcap magic number for nanosecond-resolution timestamps.
pub const MAGIC_NANOS: u32 = 0xa1b2_3c4d;
/// pcap magic number for microsecond-resolution timestamps (accepted by the reader).
pub const MAGIC_MICROS: u32 = 0xa1b2_c3d4;
/// Snapshot length written in the global header.
pub const SNAPLEN: u32 = 65_535;
/// `LINKTYPE_IEEE802_11_RADIOTAP`.
pub const LINKTYPE_IEEE802_11_RADIOTAP: u32 = 127;
/// The broadcast address.
pub const BROADCAST: MacAddr = [0xff; 6];
/// BSSID (Address 3) of every data frame: the IBSS of the simulated network.
pub const BSSID: MacAddr = [0x02, 0x6b, 0x61, 0x69, 0x72, 0x6f];
/// LLC/SNAP header at the start of data frame bodies (RFC 1042 encapsulation, EtherType 0x88B5).
pub const LLC_SNAP: [u8; 8] = [0xaa, 0xaa, 0x03, 0x00, 0x00, 0x00, 0x88, 0xb5];
/// Channel 1 centre frequency in MHz (IEEE 802.11-2016 clause 15, DSSS channel plan).
pub const CHANNEL_FREQ_MHZ: u16 = 2412;
/// Long PLCP preamble + header, in us (IEEE 802.11-2016 16.2.2: 144 + 48).
pub const PLCP_LONG_US: u64 = 192;
/// Short PLCP preamble + header, in us (IEEE 802.11-2016 16.2.2: 72 + 24).
pub const PLCP_SHORT_US: u64 = 96;
/// Length of the FCS in bytes.
pub const FCS_LEN: usize = 4;

/// The default address of node `node`: `02:00` then `node` big-endian (locally administered,
/// unicast; IEEE 802-2014 8.2: bit 1 of the first octet set = local, bit 0 clear = individual).
pub fn default_node_mac(node: NodeId) -> MacAddr {
    let n = node.to_be_bytes();
    [0x02, 0x00, n[0], n[1], n[2], n[3]]
}

/// The node of a [`default_node_mac`] address, or `None` for any other address.
pub fn node_of_default_mac(mac: MacAddr) -> Option<NodeId> {
    (mac[..2] == [0x02, 0x00]).then(|| NodeId::from_be_bytes([mac[2], mac[3], mac[4], mac[5]]))
}

fn invalid(index: usize, what: String) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidInput,
        format!("frame #{index}: {what}"),
    )
}

/// The radiotap header of a frame.
fn radiotap_of(index: usize, f: &FrameRecord) -> io::Result<RadiotapRepr> {
    let rate = f.rate_kbps / 500;
    if f.rate_kbps % 500 != 0 || rate == 0 || rate > 255 {
        return Err(invalid(
            index,
            format!(
                "rate {} kbit/s is not a multiple of 500 in (0, 127500]",
                f.rate_kbps
            ),
        ));
    }
    let plcp_us = if f.short_preamble {
        PLCP_SHORT_US
    } else {
        PLCP_LONG_US
    };
    let mut flags = FLAG_FCS_AT_END;
    if f.short_preamble {
        flags |= FLAG_SHORT_PREAMBLE;
    }
    Ok(RadiotapRepr {
        tsft_us: Some(f.start.as_nanos() / 1_000 + plcp_us),
        flags: Some(flags),
        rate_500kbps: Some(rate as u8),
        channel: Some(Channel {
            freq_mhz: CHANNEL_FREQ_MHZ,
            flags: CHANNEL_CCK | CHANNEL_2GHZ,
        }),
    })
}

/// Appends the MPDU bytes (header, body, FCS) of a frame to `out`.
fn push_mpdu(
    out: &mut Vec<u8>,
    index: usize,
    f: &FrameRecord,
    node_mac: &dyn Fn(NodeId) -> MacAddr,
) -> io::Result<()> {
    let hdr = header_len(f.kind);
    let len = f.mpdu_bytes as usize;
    match f.kind {
        FrameKind::Data if len < hdr + FCS_LEN => {
            return Err(invalid(index, format!("data MPDU of {len} bytes < 28")));
        }
        FrameKind::Rts | FrameKind::Cts | FrameKind::Ack if len != hdr + FCS_LEN => {
            return Err(invalid(
                index,
                format!("{:?} MPDU of {len} bytes, not {}", f.kind, hdr + FCS_LEN),
            ));
        }
        _ => {}
    }
    let has_ta = matches!(f.kind, FrameKind::Data | FrameKind::Rts);
    let repr = MacHeaderRepr {
        kind: f.kind,
        retry: f.retry,
        duration_us: f.duration_us,
        ra: f.rx.map_or(BROADCAST, node_mac),
        ta: has_ta.then(|| node_mac(f.tx)),
        bssid: (f.kind == FrameKind::Data).then_some(BSSID),
        seq: if f.kind == FrameKind::Data { f.seq } else { 0 },
    };
    let at = out.len();
    out.resize(at + len, 0);
    let b = &mut out[at..];
    repr.emit(b);
    let body = &mut b[hdr..len - FCS_LEN];
    if body.len() >= LLC_SNAP.len() {
        body[..LLC_SNAP.len()].copy_from_slice(&LLC_SNAP);
    }
    let fcs = crc32::crc32(&b[..len - FCS_LEN]);
    b[len - FCS_LEN..].copy_from_slice(&fcs.to_le_bytes());
    Ok(())
}

/// Writes `frames` as a pcap file (see the module doc for the layout); `node_mac` maps node
/// ids to addresses (e.g. `&default_node_mac`). Validates every frame before writing a byte.
pub fn write_pcap(
    frames: &[FrameRecord],
    node_mac: &dyn Fn(NodeId) -> MacAddr,
    w: &mut dyn Write,
) -> io::Result<()> {
    w.write_all(&pcap_bytes(frames, node_mac)?)
}

/// The bytes of the pcap file [`write_pcap`] writes, built in one buffer (no copy per frame).
pub fn pcap_bytes(
    frames: &[FrameRecord],
    node_mac: &dyn Fn(NodeId) -> MacAddr,
) -> io::Result<Vec<u8>> {
    let records: usize = frames.iter().map(|f| 16 + 32 + f.mpdu_bytes as usize).sum();
    let mut out = Vec::with_capacity(24 + records);
    pcap_build(frames, node_mac, &mut out, usize::MAX, &mut |_| {})?;
    Ok(out)
}

/// The same bytes as [`pcap_bytes`], handed to `sink` in pieces of about `chunk` bytes
/// (every record whole), so that a large capture never sits whole in memory. An invalid frame
/// stops it with an error after the records before it were handed over.
pub fn pcap_chunks(
    frames: &[FrameRecord],
    node_mac: &dyn Fn(NodeId) -> MacAddr,
    chunk: usize,
    sink: &mut dyn FnMut(&[u8]),
) -> io::Result<()> {
    let mut out = Vec::with_capacity(chunk + usize::from(u16::MAX) + 64);
    pcap_build(frames, node_mac, &mut out, chunk, sink)?;
    sink(&out);
    Ok(())
}

/// Appends the file header and the records to `out`; whenever `out` holds `chunk` bytes or
/// more, hands them to `sink` and clears it.
fn pcap_build(
    frames: &[FrameRecord],
    node_mac: &dyn Fn(NodeId) -> MacAddr,
    out: &mut Vec<u8>,
    chunk: usize,
    sink: &mut dyn FnMut(&[u8]),
) -> io::Result<()> {
    out.extend_from_slice(&MAGIC_NANOS.to_le_bytes());
    out.extend_from_slice(&2u16.to_le_bytes());
    out.extend_from_slice(&4u16.to_le_bytes());
    out.extend_from_slice(&0i32.to_le_bytes()); // thiszone
    out.extend_from_slice(&0u32.to_le_bytes()); // sigfigs
    out.extend_from_slice(&SNAPLEN.to_le_bytes());
    out.extend_from_slice(&LINKTYPE_IEEE802_11_RADIOTAP.to_le_bytes());
    for (i, f) in frames.iter().enumerate() {
        let rt = radiotap_of(i, f)?;
        let captured = rt.buffer_len() + f.mpdu_bytes as usize;
        if captured > SNAPLEN as usize {
            return Err(invalid(i, format!("{captured} bytes exceed the snaplen")));
        }
        let ns = f.start.as_nanos();
        let sec = u32::try_from(ns / NANOS_PER_SEC)
            .map_err(|_| invalid(i, "start beyond 2^32 s".to_string()))?;
        let nsec = (ns % NANOS_PER_SEC) as u32;
        let start = out.len();
        out.extend_from_slice(&sec.to_le_bytes());
        out.extend_from_slice(&nsec.to_le_bytes());
        out.extend_from_slice(&(captured as u32).to_le_bytes());
        out.extend_from_slice(&(captured as u32).to_le_bytes());
        let at = out.len();
        out.resize(at + rt.buffer_len(), 0);
        rt.emit(&mut out[at..]);
        if let Err(e) = push_mpdu(out, i, f, node_mac) {
            out.truncate(start);
            return Err(e);
        }
        if out.len() >= chunk {
            sink(out);
            out.clear();
        }
    }
    Ok(())
}

/// One frame read back from a pcap file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PcapRecord {
    /// Timestamp in ns (exact for nanosecond files; us files are scaled by 1000).
    pub ts_ns: u64,
    /// `orig_len` of the record header.
    pub orig_len: u32,
    /// The radiotap fields.
    pub radiotap: RadiotapRepr,
    /// The 802.11 header.
    pub mac: MacHeaderRepr,
    /// Length of the 802.11 frame in bytes (including the FCS if present).
    pub mpdu_bytes: u32,
    /// The frame body (between the MAC header and the FCS).
    pub body: Vec<u8>,
    /// The FCS, if radiotap says the frame includes one.
    pub fcs: Option<u32>,
    /// Whether the FCS matches the CRC-32 of header + body (`None` without FCS).
    pub fcs_valid: Option<bool>,
}

/// Why a pcap file could not be read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PcapError {
    /// The file ends inside a header or record.
    #[error("pcap truncated at byte {0}")]
    Truncated(usize),
    /// Not a pcap magic number.
    #[error("not a pcap file (magic {0:#010x})")]
    BadMagic(u32),
    /// A link type other than 127.
    #[error("link type {0}, expected 127 (IEEE 802.11 + radiotap)")]
    BadLinktype(u32),
    /// A record's radiotap header is invalid.
    #[error("record #{0}: {1}")]
    Radiotap(usize, RadiotapError),
    /// A record's 802.11 frame is invalid or unsupported.
    #[error("record #{0}: {1}")]
    Mac(usize, MacError),
    /// The radiotap header announces an FCS but the frame is shorter than its header + FCS.
    #[error("record #{0}: frame too short for its FCS")]
    ShortFcs(usize),
}

/// Reads a pcap file of radiotap + 802.11 frames of the kinds kairos writes (either byte
/// order; nanosecond or microsecond timestamps).
pub fn read_pcap(bytes: &[u8]) -> Result<Vec<PcapRecord>, PcapError> {
    let get = |off: usize, n: usize| bytes.get(off..off + n).ok_or(PcapError::Truncated(off));
    let magic_le = u32::from_le_bytes(get(0, 4)?.try_into().expect("4 bytes"));
    let (big_endian, nanos) = match magic_le {
        MAGIC_NANOS => (false, true),
        MAGIC_MICROS => (false, false),
        m if m == MAGIC_NANOS.swap_bytes() => (true, true),
        m if m == MAGIC_MICROS.swap_bytes() => (true, false),
        m => return Err(PcapError::BadMagic(m)),
    };
    let u32_at = |off: usize| -> Result<u32, PcapError> {
        let b: [u8; 4] = get(off, 4)?.try_into().expect("4 bytes");
        Ok(if big_endian {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    };
    let linktype = u32_at(20)?;
    if linktype != LINKTYPE_IEEE802_11_RADIOTAP {
        return Err(PcapError::BadLinktype(linktype));
    }
    let mut off = 24;
    let mut out = Vec::new();
    while off < bytes.len() {
        let index = out.len();
        let sec = u64::from(u32_at(off)?);
        let frac = u64::from(u32_at(off + 4)?);
        let incl = u32_at(off + 8)? as usize;
        let orig_len = u32_at(off + 12)?;
        let data = get(off + 16, incl)?;
        off += 16 + incl;
        let ts_ns = sec * NANOS_PER_SEC + if nanos { frac } else { frac * 1_000 };
        let rt = RadiotapPacket::new_checked(data).map_err(|e| PcapError::Radiotap(index, e))?;
        let radiotap = RadiotapRepr::parse(&rt).map_err(|e| PcapError::Radiotap(index, e))?;
        let mpdu = rt.payload();
        let frame = MacFrame::new_checked(mpdu).map_err(|e| PcapError::Mac(index, e))?;
        let mac = MacHeaderRepr::parse(&frame).map_err(|e| PcapError::Mac(index, e))?;
        let hdr = header_len(mac.kind);
        let has_fcs = radiotap.flags.is_some_and(|f| f & FLAG_FCS_AT_END != 0);
        let (body, fcs, fcs_valid) = if has_fcs {
            if mpdu.len() < hdr + FCS_LEN {
                return Err(PcapError::ShortFcs(index));
            }
            let end = mpdu.len() - FCS_LEN;
            let fcs = u32::from_le_bytes(mpdu[end..].try_into().expect("4 bytes"));
            let valid = crc32::crc32(&mpdu[..end]) == fcs;
            (mpdu[hdr..end].to_vec(), Some(fcs), Some(valid))
        } else {
            (mpdu[hdr..].to_vec(), None, None)
        };
        out.push(PcapRecord {
            ts_ns,
            orig_len,
            radiotap,
            mac,
            mpdu_bytes: mpdu.len() as u32,
            body,
            fcs,
            fcs_valid,
        });
    }
    Ok(out)
}
