"""The driver's side of the servo bus: dynamixel-sdk (Protocol 1.0) over pyserial.

Everything the driver says to the servos goes through :class:`Rx64Bus`, which turns the SDK's
``(result, error)`` tuples into exceptions (:mod:`fumsnake_driver.errors`) and decodes every
status packet's error byte. Start-up, configuration and torque writes use the SDK's
``PacketHandler(1.0)``. The control loop's two transactions, the goal SYNC_WRITE and the per-servo
state READ, are encoded with :mod:`fumsnake_driver.protocol1` and go straight to the SDK port's
file descriptor: one ``write()`` per transaction (the cycle's SYNC_WRITE travels in the same
``write()`` as the first READ), then one blocking ``select()`` and one ``read()`` for the status
packet. The SDK's ``rxPacket`` busy-polls a ``timeout=0`` port (about 0.28 ms of CPU per read)
and always waits its fixed ~34 ms before it reports a missing reply; its ``txPacket`` flushes the
input buffer and pyserial's ``write`` adds a ``select()`` before every send. No rclpy here.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
import select
import termios
import time

import dynamixel_sdk as sdk
import serial

from fumsnake_driver.errors import (
    CorruptReplyError,
    NoReplyError,
    PortError,
    ServoRejectedError,
)
from fumsnake_driver.protocol1 import (
    BROADCAST_ID,
    INSTRUCTION_BITS,
    PacketParser,
    ProtocolError,
    decode_packet,
    encode_read,
    encode_sync_write,
    error_names,
    wire_time_s,
)
from fumsnake_driver.rx64 import Addr

PROTOCOL_VERSION = 1.0  # a float: the SDK compares numbers; the string '1.0' selects Protocol 2
#: What a vanished port raises inside pyserial / the SDK: OSError (EIO), SerialException,
#: termios.error from tcflush (not an OSError), TypeError/AttributeError once pyserial's fd
#: is None.
PORT_FAILURES = (OSError, serial.SerialException, termios.error, TypeError, AttributeError)


@dataclass(frozen=True)
class Status:
    """A decoded status packet: the servo's error byte and the data read (if any)."""

    servo_id: int
    error: int
    data: bytes = b''

    @property
    def conditions(self) -> int:
        """Condition bits (overload, overheating, input voltage) of the error byte."""
        return self.error & ~INSTRUCTION_BITS & 0x7F

    def u8(self, offset: int) -> int:
        return self.data[offset]

    def u16(self, offset: int) -> int:
        return self.data[offset] | (self.data[offset + 1] << 8)


class Rx64Bus:
    """One serial port with RX-64 servos on it.

    Args:
        port_path: serial device (``/dev/ttyUSB0``) or the mock bus's symlink.
        baud: line rate, one the SDK accepts (1 000 000 for the stack).
        reply_timeout_s: how long a state read waits for its status packet, beyond its wire time.
    """

    def __init__(self, port_path: str, baud: int, *, reply_timeout_s: float = 0.01):
        self.port_path = port_path
        self.baud = baud
        self.reply_timeout_s = reply_timeout_s
        self._port: sdk.PortHandler | None = None
        self._ph = sdk.PacketHandler(PROTOCOL_VERSION)
        self._requests: dict[tuple[int, int, int], bytes] = {}
        #: A deferred SYNC_WRITE (see :meth:`sync_write`), sent before the next transaction.
        self._tx_pending = b''
        #: The READ sent by send_read() and not yet received: (id, address, length, deadline).
        self._pending_read: tuple[int, int, int, float] | None = None
        self._flush_next = True

    # -- port ----------------------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._port is not None

    def open(self) -> None:
        """Open the port at :attr:`baud`. Raises PortError."""
        self.close()
        port = sdk.PortHandler(self.port_path)
        try:
            if not port.openPort():
                raise PortError(f'cannot open {self.port_path}')
            if not port.setBaudRate(self.baud):
                port.closePort()
                raise PortError(f'{self.port_path}: baud {self.baud} not supported by the SDK')
        except (*PORT_FAILURES, ValueError) as exc:
            raise PortError(f'cannot open {self.port_path}: {exc}') from exc
        self._port = port
        self._tx_pending = b''
        self._pending_read = None
        self._flush_next = True

    def close(self) -> None:
        port, self._port = self._port, None
        self._tx_pending = b''
        if port is not None:
            try:
                port.closePort()
            except PORT_FAILURES:
                pass

    def _require_port(self) -> sdk.PortHandler:
        if self._port is None:
            raise PortError(f'{self.port_path} is not open')
        return self._port

    def _sdk_call(self, fn, *args):
        """Run one SDK call; an I/O exception inside it becomes PortError."""
        port = self._require_port()
        self.flush()
        self._pending_read = None  # (none in practice) the SDK clears the input before sending
        try:
            return fn(port, *args)
        except PORT_FAILURES as exc:
            port.is_using = False  # the SDK leaves its busy flag set when an exception escapes
            raise PortError(f'{self.port_path}: {exc}') from exc

    def _check(self, servo_id: int | None, result: int, error: int, what: str) -> int:
        if result == sdk.COMM_RX_TIMEOUT:
            raise NoReplyError(f'no reply to {what}', servo_id=servo_id)
        if result == sdk.COMM_RX_CORRUPT:
            raise CorruptReplyError(f'corrupt reply to {what}', servo_id=servo_id)
        if result in (sdk.COMM_TX_FAIL, sdk.COMM_TX_ERROR, sdk.COMM_PORT_BUSY):
            raise PortError(f'{what}: {self._ph.getTxRxResult(result)}', servo_id=servo_id)
        if result != sdk.COMM_SUCCESS:
            raise CorruptReplyError(f'{what}: {self._ph.getTxRxResult(result)}',
                                    servo_id=servo_id)
        if error & INSTRUCTION_BITS:
            raise ServoRejectedError(f'{what} refused: {"+".join(error_names(error))}',
                                     servo_id=servo_id, error=error)
        return error

    # -- SDK transactions ----------------------------------------------------------------------
    def ping(self, servo_id: int) -> int:
        """PING (and the SDK's follow-up READ of the model number); returns the model number."""
        model, result, error = self._sdk_call(self._ph.ping, servo_id)
        self._check(servo_id, result, error, 'PING')
        return model

    def read_block(self, servo_id: int, address: int, length: int) -> Status:
        """READ through the SDK (start-up, read-backs)."""
        data, result, error = self._sdk_call(self._ph.readTxRx, servo_id, address, length)
        self._check(servo_id, result, error, f'READ {address}+{length}')
        if len(data) != length:
            raise CorruptReplyError(f'READ {address}+{length} returned {len(data)} bytes',
                                    servo_id=servo_id)
        return Status(servo_id, error, bytes(data))

    def write(self, servo_id: int, address: int, data: bytes) -> int:
        """WRITE with status (SRL 2); returns the error byte (conditions only)."""
        result, error = self._sdk_call(self._ph.writeTxRx, servo_id, address, len(data),
                                       list(data))
        return self._check(servo_id, result, error, f'WRITE {address}')

    def write_broadcast(self, address: int, data: bytes) -> None:
        """WRITE to the broadcast ID (every servo at once, no reply)."""
        result = self._sdk_call(self._ph.writeTxOnly, BROADCAST_ID, address, len(data),
                                list(data))
        self._check(None, result, 0, f'broadcast WRITE {address}')

    def sync_write(self, address: int, data_length: int, items: dict[int, bytes], *,
                   defer: bool = False) -> None:
        """SYNC_WRITE ``items`` (servo ID -> exactly ``data_length`` bytes); no reply.

        ``defer``: hold the packet and send it in the same ``write()`` as the next transaction's
        request (one system call, and on a USB adapter one transfer, fewer per control cycle; on
        the wire the bytes follow each other either way). :meth:`flush` sends it alone.

        Raises:
            ValueError: a slice is not ``data_length`` bytes long or the packet is too long
                (nothing is sent).
            PortError: the port failed.
        """
        try:
            packet = encode_sync_write(address, data_length, items)
        except ProtocolError as exc:
            raise ValueError(str(exc)) from exc
        self._require_port()
        self._tx_pending += packet
        if not defer:
            self.flush()

    def flush(self) -> None:
        """Send a deferred SYNC_WRITE now (if any). Raises PortError."""
        if self._tx_pending:
            data, self._tx_pending = self._tx_pending, b''
            self._send(data)

    def _send(self, data: bytes) -> None:
        port = self._require_port()
        try:
            fd = port.ser.fd
            while data:
                try:
                    written = os.write(fd, data)
                except BlockingIOError:  # the adapter's transmit buffer is full: wait
                    if not select.select([], [fd], [], self.reply_timeout_s)[1]:
                        raise PortError(f'{self.port_path}: transmit buffer full for '
                                        f'{self.reply_timeout_s} s') from None
                    continue
                data = data[written:]
        except PORT_FAILURES as exc:
            raise PortError(f'{self.port_path}: {exc}') from exc

    # -- the hot path --------------------------------------------------------------------------
    def read_state(self, servo_id: int, address: int, length: int) -> Status:
        """One READ, sent and received with the package's own codec (see the module docs).

        A deferred SYNC_WRITE goes out in the same ``write()``. Status packets from other IDs
        (late replies) are skipped. Raises NoReplyError, CorruptReplyError, ServoRejectedError or
        PortError.
        """
        self.send_read(servo_id, address, length)
        return self.receive_read()

    def send_read(self, servo_id: int, address: int, length: int) -> None:
        """The first half of :meth:`read_state`: send the READ (and a deferred SYNC_WRITE).

        Until :meth:`receive_read` the reply is on the wire: the caller may do work that does
        not use the bus (its reply cannot come before its wire time). Raises PortError.
        """
        port = self._require_port()
        key = (servo_id, address, length)
        request = self._requests.get(key)
        if request is None:
            request = self._requests[key] = encode_read(servo_id, address, length)
        if self._pending_read is not None:  # a read abandoned: its reply may still come in
            self._flush_next = True
        self._pending_read = None
        try:
            if self._flush_next:  # only after a failed read: a late reply may still come in
                port.ser.reset_input_buffer()
                self._flush_next = False
        except PORT_FAILURES as exc:
            raise PortError(f'{self.port_path}: {exc}') from exc
        data, self._tx_pending = self._tx_pending + request, b''
        self._send(data)
        deadline = (time.monotonic() + wire_time_s(len(data) + 6 + length, self.baud)
                    + self.reply_timeout_s)
        self._pending_read = (servo_id, address, length, deadline)

    def receive_read(self, next_read: tuple[int, int, int] | None = None) -> Status:
        """The second half of :meth:`read_state`: wait for the status packet of the READ sent
        last and decode it.

        ``next_read`` (servo ID, address, length): a READ sent as soon as this status packet is
        complete (or has failed), before it is decoded. The bus is free then, and the next
        reply's wire time hides this one's decoding and whatever the caller does with it; its
        :meth:`receive_read` follows.

        Raises NoReplyError, CorruptReplyError, ServoRejectedError or PortError (for this read;
        ``next_read`` was sent unless PortError).
        """
        if self._pending_read is None:
            raise RuntimeError('receive_read() without send_read()')
        servo_id, address, length, deadline = self._pending_read
        self._pending_read = None
        what = f'READ {address}+{length}'
        try:
            packet = self._await_status(servo_id, deadline, what)
        except (NoReplyError, CorruptReplyError):
            self._flush_next = True  # a late or partial reply may still come in
            if next_read is not None:
                self.send_read(*next_read)
            raise
        if next_read is not None:
            self.send_read(*next_read)
        if not packet.checksum_ok:
            raise CorruptReplyError('status checksum wrong', servo_id=servo_id)
        error = packet.code
        if error & 0x80:
            raise CorruptReplyError('error byte bit 7 set', servo_id=servo_id)
        if error & INSTRUCTION_BITS:
            raise ServoRejectedError(f'{what} refused: {"+".join(error_names(error))}',
                                     servo_id=servo_id, error=error)
        if len(packet.params) != length:
            raise CorruptReplyError(f'{what} returned {len(packet.params)} bytes',
                                    servo_id=servo_id)
        return Status(servo_id, error, packet.params)

    def _await_status(self, servo_id: int, deadline: float, what: str):
        """The first whole status packet from ``servo_id`` (others, late replies, are skipped).
        Raises NoReplyError (nothing by ``deadline``), CorruptReplyError (a partial packet by
        then) or PortError."""
        port = self._require_port()
        parser = None
        try:
            fd = port.ser.fd
            while True:
                # One blocking wait per status packet: the thread sleeps (CPU and GIL free)
                # until the reply is there, and wakes once.
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not select.select([fd], [], [], remaining)[0]:
                    if parser is not None and parser.pending:
                        raise CorruptReplyError(f'truncated reply to {what}', servo_id=servo_id)
                    raise NoReplyError(f'no reply to {what}', servo_id=servo_id)
                chunk = os.read(fd, 256)
                if not chunk:
                    raise PortError(f'{self.port_path}: device disconnected')
                # fast path: the chunk is exactly one whole packet (the usual case)
                packet = decode_packet(chunk) if parser is None else None
                if packet is not None:
                    packets = (packet,)
                else:
                    if parser is None:
                        parser = PacketParser()
                    packets = parser.feed(chunk)
                for packet in packets:
                    if packet.servo_id == servo_id:
                        return packet
        except PORT_FAILURES as exc:
            raise PortError(f'{self.port_path}: {exc}') from exc


#: The cycle's state block: Torque Limit (34) .. Present Load (40), 8 bytes.
STATE_ADDRESS = Addr.TORQUE_LIMIT
STATE_LENGTH = 8
#: The slow round-robin block: Present Voltage (42), Present Temperature (43).
SLOW_ADDRESS = Addr.PRESENT_VOLTAGE
SLOW_LENGTH = 2
