"""``frames.pcap``: the frames the network model puts on the air, for Wireshark and tshark.

One record per transmission (a WSM or a relayed copy), stamped with its start time (nanosecond
pcap, link type 127 = IEEE 802.11 with a radiotap header):

* radiotap (little-endian, radiotap.org): Flags (FCS at end), Rate (500 kb/s units), Channel
  (centre frequency in MHz; 5 GHz, OFDM and half-rate, i.e. 10 MHz, flags), dBm TX power;
* IEEE 802.11 QoS Data (802.11-2016 §9.3.2.1): no To/From DS, duration 0, A1 broadcast, A2 the
  sender's address (locally administered, ``02:00`` + the node index in 4 octets), A3 the
  wildcard BSSID as OCB uses (802.11-2016 §11.21.2), a per-sender sequence number, QoS Control
  with the user priority of the access category and "no ack";
* LLC/SNAP with EtherType 0x88DC;
* the IEEE 1609.3-2016 WSMP header as ``netmodel.wsmp`` models it (§8.3: N-header with version 3,
  optional extension elements channel number / data rate / transmit power used, TPID 0, p-encoded
  PSID, length/count-encoded WSM length), unless ``network.mac.wsmp_header = false``: then the
  payload follows LLC/SNAP directly, as the model (and the ns-3 harness) sends it;
* the payload: ``payload(content)`` (bytes) padded with zeros or cut to the modelled size
  (zeros without ``payload``);
* the FCS (CRC-32, 802.11-2016 §9.2.4.8), so that each record is exactly the modelled PSDU.

Usage::

    with PcapWriter(path, config) as pcap:
        net.listen(on_air=pcap.transmission)
        env.run(until=10.0)
"""

from __future__ import annotations

import struct
import zlib

from .frames import ETHERTYPE_WSMP
from .wsmp import WSMP_VERSION, count_length, psid_length

LINKTYPE_IEEE802_11_RADIOTAP = 127
PCAP_MAGIC_NS = 0xA1B23C4D
"""pcap with nanosecond timestamps."""
BROADCAST = b"\xff" * 6
WILDCARD_BSSID = b"\xff" * 6
LLC_SNAP = b"\xaa\xaa\x03\x00\x00\x00" + struct.pack(">H", ETHERTYPE_WSMP)
USER_PRIORITY = {"AC_BK": 1, "AC_BE": 0, "AC_VI": 5, "AC_VO": 6}
"""802.1D user priority written for each access category (802.11-2016 Table 10-1)."""
QOS_NO_ACK = 0x0020
"""QoS Control ack policy "No Ack" (bits 5-6 = 01), as for group-addressed frames."""

# radiotap presence bits and flags
_FLAGS, _RATE, _CHANNEL, _TX_POWER = 1, 2, 3, 10
_FLAG_FCS = 0x10
_CHANNEL_OFDM_5GHZ_HALF = 0x0040 | 0x0100 | 0x4000
# WAVE element ids of the WSMP-N extension (1609.3-2016 Table 22)
_ELEMENT_CHANNEL, _ELEMENT_RATE, _ELEMENT_TX_POWER = 15, 16, 4


def mac_address(node: int) -> bytes:
    """The 48-bit address of ``node``: locally administered, unicast, 02:00 + the index."""
    return b"\x02\x00" + struct.pack(">I", node)


def p_encoded_psid(psid: int) -> bytes:
    """The PSID in 1-4 octets (IEEE 1609.12 p-encoding: a 0, 10, 110 or 1110 prefix)."""
    octets = psid_length(psid)
    offset, prefix = {1: (0, 0), 2: (0x80, 0x8000), 3: (0x4080, 0xC00000), 4: (0x204080, 0xE0000000)}[octets]
    return (psid - offset | prefix).to_bytes(octets, "big")


def count_encoded(value: int) -> bytes:
    """A length or count (1609.3 §8.1.3): one octet up to 127, else two with a 10 prefix."""
    return bytes([value]) if count_length(value) == 1 else (0x8000 | value).to_bytes(2, "big")


def wsmp_header(wsm) -> bytes:
    """The WSMP-N and -T headers of ``wsm`` (``wsm.header_bytes`` octets)."""
    n_header = bytes([(0x08 if wsm.extensions else 0x00) | WSMP_VERSION])  # subtype 0, option bit, version
    if wsm.extensions:
        rate = round(2 * wsm.data_rate_mbps)  # (500 kb/s units)
        power = round(wsm.tx_power_dbm) & 0xFF  # (dBm, two's complement)
        n_header += count_encoded(3) + b"".join(
            bytes([element]) + count_encoded(1) + bytes([value])
            for element, value in ((_ELEMENT_CHANNEL, wsm.channel), (_ELEMENT_RATE, rate), (_ELEMENT_TX_POWER, power)))
    return n_header + b"\x00" + p_encoded_psid(wsm.psid) + count_encoded(wsm.payload_bytes)  # TPID 0


def radiotap(rate_mbps: float, frequency_hz: float, tx_power_dbm: float) -> bytes:
    """A radiotap header with Flags (FCS at end), Rate, Channel and dBm TX power."""
    present = (1 << _FLAGS) | (1 << _RATE) | (1 << _CHANNEL) | (1 << _TX_POWER)
    fields = struct.pack("<BBHHb", _FLAG_FCS, round(2 * rate_mbps), round(frequency_hz / 1e6),
                         _CHANNEL_OFDM_5GHZ_HALF, round(tx_power_dbm))
    return struct.pack("<BBHI", 0, 0, 8 + len(fields), present) + fields


def qos_data_header(sender: int, sequence: int, access_category: str) -> bytes:
    """The 26-octet QoS Data MAC header of a broadcast from ``sender`` outside a BSS."""
    qos = USER_PRIORITY[access_category] | QOS_NO_ACK
    return (struct.pack("<BBH", 0x88, 0x00, 0) + BROADCAST + mac_address(sender) + WILDCARD_BSSID
            + struct.pack("<HH", (sequence & 0xFFF) << 4, qos))


def frame_bytes(wsm, sender: int, sequence: int, access_category: str, wsmp: bool, payload: bytes) -> bytes:
    """The MPDU of one transmission of ``wsm`` by ``sender``, FCS included."""
    body = payload[:wsm.payload_bytes].ljust(wsm.payload_bytes, b"\x00")
    mpdu = qos_data_header(sender, sequence, access_category) + LLC_SNAP + (wsmp_header(wsm) if wsmp else b"") + body
    return mpdu + struct.pack("<I", zlib.crc32(mpdu))


class PcapWriter:
    """Writes one pcap record per transmission to ``path`` (see the module docstring).

    ``config`` is the network's ``NetworkConfig`` (channel frequency, WSMP framing);
    ``payload(content) -> bytes`` turns a WSM's opaque content into its payload octets."""

    def __init__(self, path, config, payload=None):
        self.frequency_hz = config.radio.frequency_hz
        self.wsmp = config.mac.wsmp_header
        self.payload = payload
        self._sequence: dict[int, int] = {}
        self.records = 0
        self._file = open(path, "wb")
        self._file.write(struct.pack("<IHHiIII", PCAP_MAGIC_NS, 2, 4, 0, 0, 65535, LINKTYPE_IEEE802_11_RADIOTAP))

    def transmission(self, time_s, node, wsm, psdu_bytes, rate_mbps, tx_power_dbm, access_category) -> None:
        """The ``on_air`` hook of a ``Network``: a transmission starts now."""
        sequence = self._sequence.get(node, 0)
        self._sequence[node] = (sequence + 1) & 0xFFF
        body = b"" if self.payload is None or wsm.content is None else bytes(self.payload(wsm.content))
        frame = frame_bytes(wsm, node, sequence, access_category, self.wsmp, body)
        if len(frame) != psdu_bytes:
            raise RuntimeError(f"pcap: a frame of {len(frame)} octets for a PSDU of {psdu_bytes}")
        record = radiotap(rate_mbps, self.frequency_hz, tx_power_dbm) + frame
        ns = round(time_s * 1e9)
        self._file.write(struct.pack("<IIII", ns // 1_000_000_000, ns % 1_000_000_000, len(record), len(record)))
        self._file.write(record)
        self.records += 1

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> "PcapWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
