"""The emulated multidrop bus: servos, fault switches, ground truth, wire timing. Pure (no I/O).

``MockBus.transact(data, now_s)`` takes the bytes the host wrote and returns the replies with the
time each must appear on the host's side, so the pty server only sleeps and writes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import random
import threading

from fumsnake_driver import rx64
from fumsnake_driver.mock.emulated_servo import ServoEmulator, ServoPhysics
from fumsnake_driver.mock.ground_truth import GoalWrite
from fumsnake_driver.mock.plant_link import PlantLink
from fumsnake_driver.protocol1 import (
    BROADCAST_ID,
    Instruction,
    Packet,
    PacketParser,
    encode_status,
    wire_time_s,
)

#: Longest physics step; longer idle gaps are integrated in steps of this size.
MAX_STEP_S = 0.01
#: Shortest physics step: transactions closer together see the same sensor values (the real
#: servo's control loop also updates its registers at a finite rate). Keeps the emulator's CPU
#: per transaction small, so its replies are not late.
MIN_STEP_S = 0.002
_INSTRUCTION_NAMES = {int(i): i.name for i in Instruction}


@dataclass
class Faults:
    """Fault switches (see docs/driver.md for each one's meaning)."""

    absent_ids: frozenset[int] = frozenset()
    drop_reply_rate: float = 0.0
    corrupt_checksum_rate: float = 0.0
    extra_latency_s: float = 0.0
    stuck_ids: frozenset[int] = frozenset()
    overload_ids: frozenset[int] = frozenset()
    #: External torque forced on an ``overload_ids`` servo, as a multiple of its stall torque.
    overload_factor: float = 1.5

    def __post_init__(self):
        for name in ('drop_reply_rate', 'corrupt_checksum_rate'):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f'{name} must be in [0, 1], got {value}')
        if not 0.0 <= self.extra_latency_s <= 1.0:
            raise ValueError(f'extra_latency_s must be in [0, 1] s, got {self.extra_latency_s}')


@dataclass
class Reply:
    """Bytes to send and the monotonic time they are complete on the wire."""

    data: bytes
    due_s: float


@dataclass
class BusStats:
    packets: int = 0
    replies: int = 0
    dropped_replies: int = 0
    corrupted_replies: int = 0
    bad_checksum_packets: int = 0
    sync_writes: int = 0
    skipped_bytes: int = 0
    per_instruction: dict = field(default_factory=dict)


class MockBus:
    """Servos on one bus. Thread-safe: every public method takes the lock.

    ``plant``: the servos' shafts are joints of the simulated robot's plant (the servos it
    covers); without it each servo integrates its own first-order physics (:meth:`ServoEmulator
    .step`) against the external torques set with :meth:`set_external_torques`.
    """

    def __init__(self, servo_ids, *, baud: int = 1_000_000, wire_timing: bool = True,
                 physics: ServoPhysics | None = None, seed: int = 0,
                 initial_positions: dict[int, int] | None = None,
                 plant: PlantLink | None = None):
        self.baud = baud
        self.wire_timing = wire_timing
        self.plant = plant
        initial = dict(initial_positions or {})
        if plant is not None:
            for i in servo_ids:
                if plant.covers(i):
                    initial[i] = round(rx64.POSITION_CENTRE + plant.initial_position_rad(i)
                                       / rx64.POSITION_UNIT_RAD)
        self.servos = [ServoEmulator(i, physics,
                                     initial_position=initial.get(i, rx64.POSITION_CENTRE))
                       for i in servo_ids]
        self.faults = Faults()
        self.stats = BusStats()
        self._parser = PacketParser()
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self._wire_free_s = 0.0
        #: Monotonic time each servo's physics has been integrated to (None: not started).
        self._stepped_s: list[float] | None = None

    # -- configuration from the node -----------------------------------------------------------
    def set_faults(self, faults: Faults) -> None:
        with self._lock:
            self.faults = faults
            for servo in self.servos:
                servo.stuck = servo.id in faults.stuck_ids
                servo.registers_changed = True
            if self.plant is not None:
                self._push_to_plant()

    def set_external_torques(self, torques_nm: dict[int, float]) -> None:
        """External load per servo ID (servo frame, CCW positive)."""
        with self._lock:
            for servo in self.servos:
                if servo.id in torques_nm:
                    servo.external_torque_nm = torques_nm[servo.id]

    def servo(self, servo_id: int) -> ServoEmulator:
        with self._lock:
            for servo in self.servos:
                if servo.id == servo_id:
                    return servo
            raise KeyError(servo_id)

    def reset_wire(self) -> None:
        """A new host connection: forget partial packets."""
        with self._lock:
            self._parser = PacketParser()

    # -- ground truth --------------------------------------------------------------------------
    def take_goal_writes(self) -> list[GoalWrite]:
        """Goal writes since the last call (every value, accepted or refused)."""
        with self._lock:
            out = []
            for servo in self.servos:
                out.extend(servo.goal_writes)
                servo.goal_writes = []
            out.sort(key=lambda w: w.t_s)
            return out

    # -- time ----------------------------------------------------------------------------------
    def advance(self, now_s: float) -> None:
        """Step the physics of every servo up to ``now_s`` (monotonic seconds)."""
        with self._lock:
            for k in range(len(self.servos)):
                self._advance_servo(k, now_s)

    def _advance_servo(self, k: int, now_s: float) -> None:
        """Step servo ``k`` up to ``now_s``. The servos are independent (each has its own
        load, temperature and alarm), so each is integrated when it is addressed and the rest
        wait: a READ costs one servo's step, not eight (the bus, when idle, and every
        broadcast step them all)."""
        if self._stepped_s is None:  # the bus's time starts for every servo at once
            self._stepped_s = [now_s] * len(self.servos)
        dt = now_s - self._stepped_s[k]
        servo = self.servos[k]
        plant = self.plant
        if plant is not None and plant.covers(servo.id):
            # the plant steps the shaft: its state at the servo's sensor rate (as without a
            # plant); new registers went out with the packet that wrote them
            if servo.registers_changed:
                plant.push(servo, overloaded=servo.id in self.faults.overload_ids)
            if dt >= MIN_STEP_S:
                self._stepped_s[k] = now_s
                plant.pull(servo, dt)
            return
        if dt < MIN_STEP_S:
            return
        self._stepped_s[k] = now_s
        dt = min(dt, 1.0)
        if servo.id in self.faults.overload_ids:
            servo.external_torque_nm = (self.faults.overload_factor
                                        * servo.physics.stall_torque_nm)
        while dt > 1e-9:
            h = min(dt, MAX_STEP_S)
            servo.step(h)
            dt -= h

    # -- the wire ------------------------------------------------------------------------------
    def transact(self, data: bytes, now_s: float) -> list[Reply]:
        """Feed host bytes received at ``now_s``; return the replies in order."""
        with self._lock:
            replies = []
            packets = self._parser.feed(data, now_s)
            self.stats.skipped_bytes = self._parser.skipped_bytes
            start = max(now_s, self._wire_free_s) if self.wire_timing else now_s
            for packet in packets:
                end_rx = start + (wire_time_s(packet.length, self.baud) if self.wire_timing
                                  else 0.0)
                reply = self._handle(packet, now_s)
                if reply is None:
                    start = end_rx
                    continue
                servo, raw = reply
                due = end_rx + self.faults.extra_latency_s
                if self.wire_timing:
                    due += servo.return_delay_s + wire_time_s(len(raw), self.baud)
                replies.append(Reply(raw, due))
                start = due
            self._wire_free_s = start
            if self.plant is not None:
                self._push_to_plant()
            return replies

    def _push_to_plant(self) -> None:
        """Registers a packet changed go to the plant at once (the firmware acts on them)."""
        plant, overloaded = self.plant, self.faults.overload_ids
        for servo in self.servos:
            if servo.registers_changed and plant.covers(servo.id):
                plant.push(servo, overloaded=servo.id in overloaded)

    def _present(self, servo: ServoEmulator) -> bool:
        """On the bus: not switched absent, and listening at the bus's baud rate."""
        return servo.id not in self.faults.absent_ids and servo.baud_bps == self.baud

    def _handle(self, packet: Packet, now_s: float) -> tuple[ServoEmulator, bytes] | None:
        self.stats.packets += 1
        name = _INSTRUCTION_NAMES.get(packet.code) or hex(packet.code)
        self.stats.per_instruction[name] = self.stats.per_instruction.get(name, 0) + 1
        if not packet.checksum_ok:
            self.stats.bad_checksum_packets += 1
        if packet.servo_id == BROADCAST_ID:
            self.advance(now_s)
            present = [s for s in self.servos if self._present(s)]
            if packet.code == Instruction.SYNC_WRITE and packet.checksum_ok:
                self._sync_write(packet, present)
            elif packet.code != Instruction.SYNC_WRITE:
                for servo in present:
                    servo.handle(packet)
                    servo.finish_instruction()
            return None
        servo = None
        for k, candidate in enumerate(self.servos):
            if candidate.id == packet.servo_id:
                self._advance_servo(k, now_s)  # absent or not: its physics goes on
                if servo is None and self._present(candidate):
                    servo = candidate
        if servo is None:
            return None
        old_id = servo.id
        status = servo.handle(packet)
        servo.finish_instruction()
        if status is None:
            return None
        if self.faults.drop_reply_rate and self._rng.random() < self.faults.drop_reply_rate:
            self.stats.dropped_replies += 1
            return None
        error, params = status
        raw = bytearray(encode_status(old_id, error, params))
        if (self.faults.corrupt_checksum_rate
                and self._rng.random() < self.faults.corrupt_checksum_rate):
            raw[-1] ^= 0x5A
            self.stats.corrupted_replies += 1
        self.stats.replies += 1
        return servo, bytes(raw)

    def _sync_write(self, packet: Packet, present: list[ServoEmulator]) -> None:
        self.stats.sync_writes += 1
        params = packet.params
        if len(params) < 2:
            return
        address, length = params[0], params[1]
        body = params[2:]
        stride = length + 1
        if length == 0 or len(body) % stride:
            return  # malformed: the servos cannot find their slices
        by_id = {s.id: s for s in present}
        for k in range(0, len(body), stride):
            servo = by_id.get(body[k])
            if servo is not None:
                servo.apply_sync_slice(address, body[k + 1:k + stride])
