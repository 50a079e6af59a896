"""The driver's side of the servo bus: dynamixel-sdk (Protocol 1.0) over pyserial.

Everything the driver says to the servos goes through :class:`Rx64Bus`, which turns the SDK's
``(result, error)`` tuples into exceptions (:mod:`fumsnake_driver.errors`) and decodes every
status packet's error byte. Start-up, configuration and torque writes use the SDK's
``PacketHandler(1.0)``; the cycle's goal write uses ``GroupSyncWrite``. The per-servo state read
of the control loop (one READ per servo and cycle) is encoded with :mod:`fumsnake_driver.protocol1`
and received with a blocking ``select`` wait on the SDK port's file descriptor, because the SDK's
``rxPacket`` busy-polls a ``timeout=0`` port (about 0.28 ms of CPU per read) and always waits
its fixed ~34 ms before it reports a missing reply. No rclpy here.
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
    encode_read,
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
        spin_s: a state read polls without blocking until this long after its reply is due
            (its wire time), then blocks in select() for the rest of the timeout.
    """

    def __init__(self, port_path: str, baud: int, *, reply_timeout_s: float = 0.01,
                 spin_s: float = 0.0):
        self.port_path = port_path
        self.baud = baud
        self.reply_timeout_s = reply_timeout_s
        self.spin_s = spin_s
        self._port: sdk.PortHandler | None = None
        self._ph = sdk.PacketHandler(PROTOCOL_VERSION)
        self._sync: dict[tuple[int, int], sdk.GroupSyncWrite] = {}
        self._requests: dict[tuple[int, int, int], bytes] = {}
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
        self._sync.clear()

    def close(self) -> None:
        port, self._port = self._port, None
        self._sync.clear()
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

    def sync_write(self, address: int, data_length: int, items: dict[int, bytes]) -> None:
        """SYNC_WRITE ``items`` (servo ID -> exactly ``data_length`` bytes); no reply."""
        key = (address, data_length)
        group = self._sync.get(key)
        if group is None:
            group = sdk.GroupSyncWrite(self._require_port(), self._ph, address, data_length)
            self._sync[key] = group
        group.clearParam()
        for servo_id, data in items.items():
            if len(data) != data_length:  # the SDK would silently send a malformed packet
                raise ValueError(f'sync slice for {servo_id}: {len(data)} != {data_length}')
            group.addParam(servo_id, list(data))
        try:
            result = group.txPacket()
        except PORT_FAILURES as exc:
            self._require_port().is_using = False
            raise PortError(f'{self.port_path}: {exc}') from exc
        self._check(None, result, 0, 'SYNC_WRITE')

    # -- the hot path --------------------------------------------------------------------------
    def read_state(self, servo_id: int, address: int, length: int) -> Status:
        """One READ, sent and received with the package's own codec (see the module docs).

        Status packets from other IDs (late replies) are skipped. Raises NoReplyError,
        CorruptReplyError, ServoRejectedError or PortError.
        """
        port = self._require_port()
        key = (servo_id, address, length)
        request = self._requests.get(key)
        if request is None:
            request = self._requests[key] = encode_read(servo_id, address, length)
        expected = 6 + length
        deadline = (time.monotonic() + wire_time_s(len(request) + expected, self.baud)
                    + self.reply_timeout_s)
        parser = PacketParser()
        try:
            fd = port.ser.fd
            if self._flush_next:  # only after a failed read: a late reply may still come in
                port.ser.reset_input_buffer()
                self._flush_next = False
            sent = time.monotonic()
            os.write(fd, request)
            # Poll (non-blocking reads) around the moment the reply is due, then block: a
            # select() wake-up costs ~50 us, a quarter of the whole transaction at 1 Mbps.
            due = sent + wire_time_s(len(request) + expected, self.baud)
            spin_from, spin_until = due - SPIN_LEAD_S, due + self.spin_s
            while True:
                now = time.monotonic()
                remaining = deadline - now
                if remaining <= 0:
                    if parser.pending:
                        raise CorruptReplyError(f'truncated reply to READ {address}+{length}',
                                                servo_id=servo_id)
                    raise NoReplyError(f'no reply to READ {address}+{length}',
                                       servo_id=servo_id)
                if now < spin_from:  # block until shortly before the reply is due
                    ready, _, _ = select.select([fd], [], [], spin_from - now)
                    if not ready:
                        continue
                    chunk = os.read(fd, 256)
                elif now < spin_until:
                    try:
                        chunk = os.read(fd, 256)
                    except BlockingIOError:
                        continue
                    if not chunk:  # VMIN 0: nothing yet (EOF is only told by select below)
                        continue
                else:
                    ready, _, _ = select.select([fd], [], [], remaining)
                    if not ready:
                        continue
                    chunk = os.read(fd, 256)
                if not chunk:
                    raise PortError(f'{self.port_path}: device disconnected')
                for packet in parser.feed(chunk):
                    if packet.servo_id != servo_id:
                        continue
                    if not packet.checksum_ok:
                        raise CorruptReplyError('status checksum wrong', servo_id=servo_id)
                    error = packet.code
                    if error & 0x80:
                        raise CorruptReplyError('error byte bit 7 set', servo_id=servo_id)
                    if error & INSTRUCTION_BITS:
                        raise ServoRejectedError(
                            f'READ {address}+{length} refused: {"+".join(error_names(error))}',
                            servo_id=servo_id, error=error)
                    if len(packet.params) != length:
                        raise CorruptReplyError(
                            f'READ {address}+{length} returned {len(packet.params)} bytes',
                            servo_id=servo_id)
                    return Status(servo_id, error, packet.params)
        except PORT_FAILURES as exc:
            raise PortError(f'{self.port_path}: {exc}') from exc
        except (NoReplyError, CorruptReplyError):
            self._flush_next = True
            raise


#: A state read starts polling this long before its reply is due (a select() timeout wakes a
#: little late).
SPIN_LEAD_S = 50e-6

#: The cycle's state block: Torque Limit (34) .. Present Load (40), 8 bytes.
STATE_ADDRESS = Addr.TORQUE_LIMIT
STATE_LENGTH = 8
#: The slow round-robin block: Present Voltage (42), Present Temperature (43).
SLOW_ADDRESS = Addr.PRESENT_VOLTAGE
SLOW_LENGTH = 2
