"""The Protocol 2.0 codec against the e-manual's worked examples and the SDK's own code."""

from __future__ import annotations

import random

import pytest
from dynamixel_sdk import PacketHandler

from linkwright.rig import protocol as p

# Instruction and status packets printed in the e-manual (Protocol 2.0 page).
MANUAL_EXAMPLES = {
    "ping ID 1": "FF FF FD 00 01 03 00 01 19 4E",
    "ping status, model 1030": "FF FF FD 00 01 07 00 55 00 06 04 26 65 5D",
    "read 4 bytes at 132": "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15",
    "read status, 166": "FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0",
    "write 512 at 116": "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89",
    "write status": "FF FF FD 00 01 04 00 55 00 A1 0C",
    "sync read 132, IDs 1 2": "FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA",
    "sync write 116, IDs 1 2": (
        "FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87"
    ),
    "reboot ID 1": "FF FF FD 00 01 03 00 08 2F 4E",
}


def test_ping_to_id_1_is_the_manual_packet() -> None:
    assert p.encode_packet(1, p.INST_PING) == bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E")


@pytest.mark.parametrize("name", sorted(MANUAL_EXAMPLES))
def test_manual_examples_encode_and_parse_back(name: str) -> None:
    raw = bytes.fromhex(MANUAL_EXAMPLES[name])
    (packet,) = p.PacketParser().feed(raw)
    assert packet.crc_ok
    assert packet.size_bytes == len(raw)
    assert p.encode_packet(packet.dxl_id, packet.instruction, packet.params) == raw


def test_crc_table_and_values_match_the_sdk() -> None:
    sdk = PacketHandler(2.0)
    # a one-byte message from CRC 0 reads the table entry straight out
    assert [sdk.updateCRC(0, [b], 1) for b in range(256)] == list(p.CRC_TABLE)
    rng = random.Random(6)
    for _ in range(500):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))
        assert p.crc16(data) == sdk.updateCRC(0, list(data), len(data))


def test_stuffing_inserts_fd_after_the_header_pattern() -> None:
    assert p.stuff(b"\x03\xff\xff\xfd\x01") == b"\x03\xff\xff\xfd\xfd\x01"
    assert p.stuff(b"\xff\xff\xfd\xfd") == b"\xff\xff\xfd\xfd\xfd"
    assert p.unstuff(b"\x03\xff\xff\xfd\xfd\x01") == b"\x03\xff\xff\xfd\x01"


def test_stuffing_round_trips_header_heavy_payloads() -> None:
    rng = random.Random(7)
    for _ in range(2000):
        payload = bytes(rng.choice((0xFF, 0xFD, 0x00, 0x55)) for _ in range(rng.randrange(30)))
        assert p.unstuff(p.stuff(payload)) == payload
        assert b"\xff\xff\xfd\xff\xff\xfd" not in p.stuff(payload) or payload.count(0xFD) > 1


class _CapturePort:
    """Just enough of a PortHandler for the SDK's txPacket to hand us its bytes."""

    def __init__(self) -> None:
        self.is_using = False
        self.sent = b""

    def clearPort(self) -> None:  # noqa: N802 - the SDK's name
        pass

    def writePort(self, packet: list[int]) -> int:  # noqa: N802
        self.sent = bytes(packet)
        return len(packet)


def _sdk_write_packet(data: list[int]) -> bytes:
    port = _CapturePort()
    txpacket = [0] * (12 + len(data))
    txpacket[4], txpacket[5], txpacket[6], txpacket[7] = 1, len(data) + 5, 0, p.INST_WRITE
    txpacket[8 : 10 + len(data)] = [116, 0, *data]
    assert PacketHandler(2.0).txPacket(port, txpacket) == 0
    return port.sent


def test_sdk_packets_equal_ours_byte_for_byte() -> None:
    data = [0x00, 0x02, 0x00, 0x00]
    assert _sdk_write_packet(data) == p.encode_packet(1, p.INST_WRITE, bytes([116, 0, *data]))


def test_parser_reads_the_sdks_unstuffed_header_pattern() -> None:
    # dynamixel_sdk 4.1.0's txPacket drops addStuffing's result when stuffing grows the
    # packet, so FF FF FD goes out unstuffed; the virtual servo must still read it.
    data = [0xFF, 0xFF, 0xFD, 0x00]
    sent = _sdk_write_packet(data)
    assert sent != p.encode_packet(1, p.INST_WRITE, bytes([116, 0, *data]))
    (packet,) = p.PacketParser().feed(b"\x00\xff" + sent)  # leading noise is skipped
    assert packet.crc_ok and packet.params == bytes([116, 0, *data])


def test_parser_flags_a_bad_crc_and_waits_for_partial_packets() -> None:
    raw = bytearray(p.encode_packet(1, p.INST_PING))
    raw[-1] ^= 0x01
    parser = p.PacketParser()
    assert parser.feed(bytes(raw[:5])) == []
    (packet,) = parser.feed(bytes(raw[5:]))
    assert not packet.crc_ok
