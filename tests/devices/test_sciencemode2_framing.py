"""ScienceMode2 framing against byte-exact vectors worked out from the protocol document (v1.24, s. 2.2,
Tables 5 and 6, s. 4 command tables), and cross-checked against pyScienceMode, an independent
implementation, for every command, with its documented departures from the document asserted.

Notation in the derivations: the CRC register is shown after each byte of the stuffed body
("byte->register"), for CRC-8 polynomial 0x07 (x^8 + x^2 + x + 1), initial 0, no reflection, no final XOR.
One byte b from register r gives T[r ^ b], where T[v] = v * x^8 mod P.
"""

from __future__ import annotations

import crccheck
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pysciencemode import utils as psm

from fesdash.devices.sciencemode2 import commands as c
from fesdash.devices.sciencemode2.framing import (
    FrameReader,
    FramingError,
    Packet,
    crc8,
    decode_frame,
    encode_packet,
    stuff,
    unstuff,
)

# --- CRC -----------------------------------------------------------------------------------------------


def test_crc_check_value_of_the_catalogue():
    # The published check value of CRC-8 (poly 0x07, init 0, refin/refout false, xorout 0; "CRC-8/SMBUS" in
    # Greg Cook's catalogue of parametrised CRC algorithms) over ASCII "123456789" is 0xF4.
    assert crc8(b"123456789") == 0xF4


def test_crc_of_one_byte_is_polynomial_remainder():
    # 0x04 is x^2; times x^8 gives x^10. With x^8 = x^2 + x + 1 (mod P): x^10 = x^4 + x^3 + x^2 = 0x1C.
    assert crc8(b"\x04") == 0x1C
    # 0x80 is x^7; x^15 = x^7 * x^8 = x^9 + x^8 + x^7 = (x^3 + x^2 + x) + (x^2 + x + 1) + x^7
    #   = x^7 + x^3 + 1 = 0x89 (coefficients mod 2).
    assert crc8(b"\x80") == 0x89


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=130))
def test_crc_agrees_with_crccheck(data):
    assert crc8(data) == crccheck.crc.Crc8Smbus.calc(data)


# --- byte-exact vectors --------------------------------------------------------------------------------


def test_watchdog_packet_0():
    # Watchdog (command 4, s. 4.1) with packet number 0: body 00 04 (nothing to stuff), length 2.
    # CRC: 00->00, 04->1C (x^10 mod P above). Checksum stuffed: 0x1C ^ 0x55 = 0x49; length 0x02 ^ 0x55 = 0x57.
    assert c.watchdog(0) == bytes.fromhex("F0 81 49 81 57 00 04 0F")


def test_init_ack_with_packet_number_equal_to_stop_byte_is_stuffed():
    # InitAck (2) echoing Init number 15 = 0x0F, the stop byte: stuffed to 81 5A (0x0F ^ 0x55 = 0x5A).
    # Result 0 accepted. Stuffed body 81 5A 02 00, length 4 -> 0x51.
    # CRC register: 81->8E, 5A->22, 02->E0, 00->AE; stuffed 0xAE ^ 0x55 = 0xFB.
    assert c.init_ack(15) == bytes.fromhex("F0 81 FB 81 51 81 5A 02 00 0F")


def test_stop_with_packet_number_equal_to_stuffing_byte_is_stuffed():
    # StopChannelListMode (34 = 0x22), number 129 = 0x81 (the stuffing byte) -> 81 D4 (0x81 ^ 0x55).
    # Body 81 D4 22, length 3 -> 0x56. CRC: 81->8E, D4->81, 22->60; 0x60 ^ 0x55 = 0x35.
    assert c.stop_channel_list_mode(129) == bytes.fromhex("F0 81 35 81 56 81 D4 22 0F")


def test_get_stimulation_mode_with_packet_number_equal_to_start_byte():
    # GetStimulationMode (10 = 0x0A), number 240 = 0xF0 (the start byte) -> 81 A5. 0x0A is not escaped
    # (it is not in Table 6). Body 81 A5 0A, length 3 -> 0x56. CRC: 81->8E, A5->D1, 0A->0F; 0x0F^0x55=0x5A.
    assert c.get_stimulation_mode(240) == bytes.fromhex("F0 81 5A 81 56 81 A5 0A 0F")


def test_init_channel_list_mode_25_hz_channel_1():
    # InitChannelListMode (30 = 0x1E), number 1: low frequency factor 0; active channels bit 0 (channel 1)
    # = 0x01; low frequency channels 0x00; inter pulse interval 8 ms coded (8 - 1.5) / 0.5 = 13 = 0x0D;
    # main interval 40 ms (25 Hz) coded (40 - 1) / 0.5 = 78 = 0x004E, MSB 00 then LSB 4E; execution 0.
    # Body 01 1E 00 01 00 0D 00 4E 00 (9 bytes -> 0x09 ^ 0x55 = 0x5C).
    # CRC: 01->07, 1E->4F, 00->EA, 01->9F, 00->D4, 0D->01, 00->07, 4E->F8, 00->E6; 0xE6 ^ 0x55 = 0xB3.
    config = c.ChannelListConfig(active_channels=(1,), main_interval_ms=40.0, inter_pulse_interval_ms=8.0)
    expected = bytes.fromhex("F0 81 B3 81 5C 01 1E 00 01 00 0D 00 4E 00 0F")
    assert c.init_channel_list_mode(1, config) == expected


def test_start_channel_list_mode_stuffs_pulse_width_and_current():
    # StartChannelListMode (32 = 0x20), number 2, one channel: mode 0, pulse width 240 us = 0x00F0 (MSB 00,
    # LSB F0 = start byte -> 81 A5), current 15 mA = 0x0F (stop byte -> 81 5A).
    # Body 02 20 00 00 81 A5 81 5A (8 bytes -> 0x5D).
    # CRC: 02->0E, 20->CA, 00->78, 00->6F, 81->84, A5->E7, 81->35, 5A->0A; 0x0A ^ 0x55 = 0x5F.
    pulses = (c.ChannelPulse(pulse_width_us=240, current_ma=15),)
    assert c.start_channel_list_mode(2, pulses) == bytes.fromhex("F0 81 5F 81 5D 02 20 00 00 81 A5 81 5A 0F")


def test_start_channel_list_mode_two_byte_pulse_width():
    # 300 us = 0x012C: MSB 01, LSB 2C; 20 mA = 0x14. Body 03 20 00 01 2C 14 (6 -> 0x53).
    # CRC: 03->09, 20->DF, 00->13, 01->7E, 2C->B9, 14->4A; 0x4A ^ 0x55 = 0x1F.
    pulses = (c.ChannelPulse(pulse_width_us=300, current_ma=20),)
    assert c.start_channel_list_mode(3, pulses) == bytes.fromhex("F0 81 1F 81 53 03 20 00 01 2C 14 0F")


def test_stuffing_key_and_0x0a_are_not_escaped():
    # Table 6: "Every constant ..., except the stuffing key, is escaped": 0x55 goes out as it is; 0x0A is
    # not a constant of the table at all.
    assert stuff(bytes((0x55, 0x0A))) == bytes((0x55, 0x0A))
    assert stuff(bytes((0xF0, 0x0F, 0x81))) == bytes.fromhex("81 A5 81 5A 81 D4")


def test_checksum_byte_may_look_like_a_stop_byte():
    # Watchdog number 220 (0xDC): CRC 0x5A, stuffed 0x5A ^ 0x55 = 0x0F, which is the stop byte value
    # at the checksum's fixed position. The reader parses the header by position and still decodes it.
    frame = c.watchdog(220)
    assert frame == bytes.fromhex("F0 81 0F 81 57 DC 04 0F")
    assert FrameReader().feed(frame) == [Packet(220, c.Command.WATCHDOG)]
    frame = c.watchdog(196)  # CRC 0xA5 -> checksum byte 0xF0, like a start byte
    assert frame[2] == 0xF0
    assert FrameReader().feed(frame) == [Packet(196, c.Command.WATCHDOG)]


# --- every special byte stuffed, round trip ------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 255), st.integers(0, 255), st.binary(max_size=60))
def test_round_trip_and_no_raw_special_byte_in_body(number, command, data):
    frame = encode_packet(number, command, data)
    body = frame[5:-1]
    assert 0xF0 not in body and 0x0F not in body
    # every 0x81 in the body starts an escape of one of the three constants
    i = 0
    while i < len(body):
        if body[i] == 0x81:
            assert body[i + 1] ^ 0x55 in (0xF0, 0x0F, 0x81)
            i += 2
        else:
            i += 1
    specials = sum(b in (0xF0, 0x0F, 0x81) for b in bytes((number, command)) + data)
    assert len(body) == 2 + len(data) + specials
    assert decode_frame(frame) == Packet(number, command, data)


def test_command_data_too_long_refused():
    with pytest.raises(FramingError, match="shorter than 61"):
        encode_packet(0, 32, bytes(61))


# --- malformed frames refused --------------------------------------------------------------------------


GOOD = c.watchdog(7)


def test_bad_checksum_refused():
    bad = bytearray(GOOD)
    bad[2] ^= 0x01
    with pytest.raises(FramingError, match="checksum"):
        decode_frame(bytes(bad))
    assert isinstance(FrameReader().feed(bytes(bad))[0], FramingError)


def test_wrong_length_refused():
    bad = bytearray(c.init_ack(3))
    bad[4] = ((bad[4] ^ 0x55) - 1) ^ 0x55  # says 2 body bytes where there are 3
    with pytest.raises(FramingError, match="data length"):
        decode_frame(bytes(bad))
    results = FrameReader().feed(bytes(bad) + GOOD)
    assert any(isinstance(r, FramingError) for r in results)
    assert results[-1] == Packet(7, c.Command.WATCHDOG)


def test_truncated_frame_refused_and_next_frame_found():
    with pytest.raises(FramingError):
        decode_frame(GOOD[:-1])
    reader = FrameReader()
    results = reader.feed(GOOD[:-2] + GOOD)  # the sender restarted: second start byte inside the packet
    assert isinstance(results[0], FramingError) and "start byte" in str(results[0])
    assert results[1] == Packet(7, c.Command.WATCHDOG)
    assert reader.pending == 0


def test_stray_bytes_refused():
    results = FrameReader().feed(b"\x00\x13garbage" + GOOD)
    assert isinstance(results[0], FramingError) and "stray" in str(results[0])
    assert results[-1] == Packet(7, c.Command.WATCHDOG)


def test_lone_escape_and_foreign_escape_refused():
    with pytest.raises(FramingError, match="escape"):
        unstuff(bytes((0x01, 0x81)))
    with pytest.raises(FramingError, match="never escapes"):
        unstuff(bytes((0x81, 0x00)))
    with pytest.raises(FramingError, match="unescaped"):
        unstuff(bytes((0x01, 0x0F)))


def test_incomplete_frame_waits_for_the_rest():
    reader = FrameReader()
    assert reader.feed(GOOD[:4]) == []
    assert reader.feed(GOOD[4:]) == [Packet(7, c.Command.WATCHDOG)]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_reader_never_raises_on_noise_and_recovers(noise):
    reader = FrameReader()
    results = reader.feed(noise)
    assert all(isinstance(r, (Packet, FramingError)) for r in results)
    # after noise, a good frame still comes through (possibly preceded by errors about the leftovers)
    results = reader.feed(GOOD + GOOD)
    assert results[-1] == Packet(7, c.Command.WATCHDOG)


# --- cross-check against pyScienceMode -----------------------------------------------------------------

# pyScienceMode (utils.packet_construction) escapes a different set of bytes in the command data and never
# inserts the escape byte for the packet number and the command; both are departures from the document.
PSM_ESCAPED = {0xF0, 0x0F, 0x81, 0x55, 0x0A}


def pysciencemode_rule(number: int, command: int, data: bytes) -> bytes:
    """pyScienceMode's framing as its code reads, written with our primitives: packet number and command
    are XORed with the key *without* the 0x81 escape when they are in its set; command data bytes in its
    set (which adds 0x55 and 0x0A to the document's three) are escaped."""
    body = bytearray(b ^ 0x55 if b in PSM_ESCAPED else b for b in (number, command))
    for b in data:
        body += bytes((0x81, b ^ 0x55)) if b in PSM_ESCAPED else bytes((b,))
    return bytes((0xF0, 0x81, crc8(bytes(body)) ^ 0x55, 0x81, len(body) ^ 0x55)) + bytes(body) + b"\x0f"


def psm_frame(number: int, name: str, data: bytes | None) -> bytes:
    return psm.packet_construction(number, name, None if data is None else list(data))


CONFIG = c.ChannelListConfig(active_channels=(1, 2), main_interval_ms=40.0)
COMMANDS = [
    # (pyScienceMode's name, our command, our data, our encoder)
    ("Watchdog", c.Command.WATCHDOG, None, c.watchdog),
    ("GetStimulationMode", c.Command.GET_STIMULATION_MODE, None, c.get_stimulation_mode),
    ("StopChannelListMode", c.Command.STOP_CHANNEL_LIST_MODE, None, c.stop_channel_list_mode),
    ("InitAck", c.Command.INIT_ACK, b"\x00", c.init_ack),
    ("InitChannelListMode", c.Command.INIT_CHANNEL_LIST_MODE, c.init_channel_list_mode_data(CONFIG),
     lambda n: c.init_channel_list_mode(n, CONFIG)),
    ("StartChannelListMode", c.Command.START_CHANNEL_LIST_MODE,
     c.start_channel_list_mode_data((c.ChannelPulse(300, 20), c.ChannelPulse(240, 15))),
     lambda n: c.start_channel_list_mode(n, (c.ChannelPulse(300, 20), c.ChannelPulse(240, 15)))),
    ("SinglePulse", c.Command.SINGLE_PULSE, bytes((0, 0x01, 0x2C, 20)),
     lambda n: c.single_pulse(n, 1, c.ChannelPulse(300, 20))),
    # the device's side too: pyScienceMode's constructor can build those packets as well
    ("Init", c.Command.INIT, b"\x01", c.init),
    ("StartChannelListModeAck", c.Command.START_CHANNEL_LIST_MODE_ACK, b"\xf8",
     lambda n: c.ack(n, c.Command.START_CHANNEL_LIST_MODE_ACK, c.BUSY_ERROR)),
    ("StimulationError", c.Command.STIMULATION_ERROR, b"\xfe", lambda n: c.stimulation_error(n, -2)),
]


@pytest.mark.parametrize(("name", "command", "data", "encoder"), COMMANDS, ids=[row[0] for row in COMMANDS])
def test_cross_check_every_command_and_every_packet_number(name, command, data, encoder):
    differ = 0
    for number in range(256):
        ours = encoder(number)
        theirs = psm_frame(number, name, data)
        assert ours == encode_packet(number, command, data or b"")
        assert theirs == pysciencemode_rule(number, command, data or b"")  # we read its code right
        if number in PSM_ESCAPED or command in PSM_ESCAPED:
            # pyScienceMode skips the escape: packet number n arrives as n ^ 0x55 (15 -> 0x5A, 0x81 -> 0xD4,
            # 0xF0 -> 0xA5; 0x0A and 0x55, which the document does not stuff at all, -> 0x5F and 0x00), and
            # so does command 10 (GetStimulationMode).
            assert theirs != ours
            decoded = decode_frame(theirs)
            assert decoded.number == (number ^ 0x55 if number in PSM_ESCAPED else number)
            assert decoded.command == (command ^ 0x55 if command in PSM_ESCAPED else command)
            differ += 1
        else:
            assert theirs == ours
    assert differ == (256 if command in PSM_ESCAPED else 5)


def test_get_stimulation_mode_command_byte_differs():
    # Command 10 = 0x0A is in pyScienceMode's set, so it sends 0x0A ^ 0x55 = 0x5F = 95, an unknown command
    # to the device; the document leaves 0x0A alone and so do we.
    theirs = psm_frame(1, "GetStimulationMode", None)
    assert decode_frame(theirs).command == 0x5F
    assert decode_frame(c.get_stimulation_mode(1)).command == c.Command.GET_STIMULATION_MODE


def test_stuffing_key_in_command_data_differs():
    # A current of 85 mA (0x55) or 10 mA (0x0A): the document sends the byte as it is; pyScienceMode escapes
    # it (81 00 and 81 5F), an escape of a byte the document never escapes, which we refuse.
    for current in (0x55, 0x0A):
        pulses = (c.ChannelPulse(300, current),)
        ours = c.start_channel_list_mode(3, pulses)
        theirs = psm_frame(3, "StartChannelListMode", c.start_channel_list_mode_data(pulses))
        assert ours[-2] == current and theirs[-3:-1] == bytes((0x81, current ^ 0x55))
        assert decode_frame(ours).data[-1] == current
        with pytest.raises(FramingError, match="never escapes"):
            decode_frame(theirs)


def test_our_decoder_reads_pysciencemode_frames_where_they_agree():
    data = c.start_channel_list_mode_data((c.ChannelPulse(500, 130),))
    theirs = psm_frame(42, "StartChannelListMode", data)
    assert decode_frame(theirs) == Packet(42, c.Command.START_CHANNEL_LIST_MODE, data)
