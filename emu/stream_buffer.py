"""FreeRTOS stream and message buffers (FreeRTOS 10.5's stream_buffer.c, as in ESP-IDF 5).

One writer and one reader: a blocked reader or writer waits on its own task notification
(index 0, ``xTaskNotifyWait``; the call clears that notification's state first), and the other
side wakes it with ``xTaskNotify(..., eNoAction)``. A stream buffer of ``size`` bytes holds
``size`` bytes; a send wakes the reader once the buffer holds its trigger level; a receive that
waits waits only for the buffer to be non-empty. A message buffer stores each message after a
4-byte length (``size_t`` on the ESP32), writes a message whole or not at all, and returns 0 to
a reader whose buffer is too small (the message stays).
"""

from __future__ import annotations

from collections import deque
from typing import Any

from emu.kernel import ABORTED, caller_site, current_kernel, portMAX_DELAY
from emu.rtos_objects import KObject

sbBYTES_TO_STORE_MESSAGE_LENGTH = 4


class StreamBuffer(KObject):
    """A stream buffer (``is_message`` False) or a message buffer."""

    def __init__(self, k: Any, size: int, trigger: int, is_message: bool, site: str) -> None:
        self.kind = "message_buffer" if is_message else "stream_buffer"
        super().__init__(k, None, site)
        what = "xMessageBufferCreate" if is_message else "xStreamBufferCreate"
        if is_message and size <= sbBYTES_TO_STORE_MESSAGE_LENGTH:
            k._misuse(f"{what}: size {size} cannot hold a message (must exceed "
                      f"{sbBYTES_TO_STORE_MESSAGE_LENGTH} bytes)")
        if size <= 0:
            k._misuse(f"{what}: size {size}")
        if trigger > size:
            k._misuse(f"{what}: trigger level {trigger} above the size {size}")
        self.size = int(size)
        self.trigger = max(1, int(trigger))
        self.is_message = is_message
        self.data = bytearray()  # stream bytes
        self.messages: deque[bytes] = deque()  # message buffer contents
        self.used = 0  # bytes in the buffer (message lengths included)
        self.reader: Any = None  # xTaskWaitingToReceive
        self.writer: Any = None  # xTaskWaitingToSend

    # the wait-list protocol of the deadlock report and the deletion check
    @property
    def tasks_waiting(self) -> list:
        return [t for t in (self.reader, self.writer) if t is not None]

    def spaces(self) -> int:
        return self.size - self.used

    def _write(self, data: bytes, space: int, required: int) -> int:
        """prvWriteMessageToBuffer: what fits of a stream, a message whole or nothing."""
        if self.is_message:
            if space < required:
                return 0
            self.messages.append(bytes(data))
            self.used += len(data) + sbBYTES_TO_STORE_MESSAGE_LENGTH
            return len(data)
        n = min(len(data), space)
        if n:
            self.data += data[:n]
            self.used += n
        return n

    def _read(self, max_len: int) -> bytes | None:
        """prvReadMessageFromBuffer: up to ``max_len`` stream bytes, or the next message if it
        fits (None: it does not; it stays)."""
        if self.is_message:
            m = self.messages[0]
            if len(m) > max_len:
                return None
            self.messages.popleft()
            self.used -= len(m) + sbBYTES_TO_STORE_MESSAGE_LENGTH
            return m
        n = min(max_len, len(self.data))
        out = bytes(self.data[:n])
        del self.data[:n]
        self.used -= n
        return out

    def _complete(self, side: str, woken: Any, isr: bool) -> None:
        """sbSEND_COMPLETED / sbRECEIVE_COMPLETED: notify the task waiting on the other side."""
        from emu.freertos import _from_isr, _notify, eNoAction
        t = getattr(self, side)
        if t is None:
            return
        setattr(self, side, None)
        k = self.k
        if isr:
            _from_isr(k, woken, lambda: _notify(k, t, 0, eNoAction))
        else:
            _notify(k, t, 0, eNoAction)

    def send(self, data: Any, length: int, ticks: int, woken: Any = None,
             isr: bool = False) -> int:
        """xStreamBufferSend / xMessageBufferSend (and FromISR): bytes written."""
        from emu.freertos import xTaskNotifyStateClear, xTaskNotifyWait
        k = self.k
        what = f"x{'Message' if self.is_message else 'Stream'}BufferSend"
        if not isr:
            k.sched_point()
        self._alive(what)
        data = _bytes(k, data, length, what)
        required = len(data)
        if self.is_message:
            required += sbBYTES_TO_STORE_MESSAGE_LENGTH
            if required > self.size:
                ticks = 0  # it can never fit: no wait
        space = 0
        if isr:
            ticks = 0
        if ticks:
            forever = ticks >= portMAX_DELAY
            deadline = 0 if forever else k.tick_now() + ticks
            me = k._check_may_block(what)
            while True:
                space = self.spaces()
                if space >= required:
                    break
                xTaskNotifyStateClear(None)
                if self.writer is not None:
                    k._misuse(f"{what}: a second task waits to send to {self.describe()} "
                              f"(configASSERT: one writer)")
                self.writer = me
                xTaskNotifyWait(0, 0, None, ticks)
                self.writer = None
                if me.wake_result is ABORTED:
                    break
                if not forever:
                    ticks = deadline - k.tick_now()
                    if ticks <= 0:
                        break
        if space == 0:
            space = self.spaces()
        n = self._write(data, space, required)
        if n:
            if k._mon:
                k._api_event("send", self, True, self.used, sync=True)
            if self.used >= self.trigger:
                self._complete("reader", woken, isr)
        elif k._mon:
            k._api_event("send", self, False, self.used)
        if not isr:
            k._maybe_yield()
        return n

    def receive(self, buf: Any, length: int, ticks: int, woken: Any = None,
                isr: bool = False) -> int:
        """xStreamBufferReceive / xMessageBufferReceive (and FromISR): bytes received."""
        from emu.freertos import xTaskNotifyStateClear, xTaskNotifyWait
        k = self.k
        what = f"x{'Message' if self.is_message else 'Stream'}BufferReceive"
        if not isr:
            k.sched_point()
        self._alive(what)
        if isr:
            ticks = 0
        if ticks and self.used == 0:
            me = k._check_may_block(what)
            xTaskNotifyStateClear(None)
            if self.reader is not None:
                k._misuse(f"{what}: a second task waits to receive from {self.describe()} "
                          f"(configASSERT: one reader)")
            self.reader = me
            xTaskNotifyWait(0, 0, None, ticks)
            self.reader = None
        got = 0
        if self.used:
            out = self._read(int(length))
            if out is not None:
                got = len(out)
                _store(k, buf, out, what)
        if got:
            if k._mon:
                k._api_event("receive", self, True, self.used, sync=False)
            self._complete("writer", woken, isr)
        elif k._mon:
            k._api_event("receive", self, False, self.used)
        if not isr:
            k._maybe_yield()
        return got

    def reset(self) -> int:
        """xStreamBufferReset: pdPASS, or pdFAIL while a task waits on either side."""
        if self.reader is not None or self.writer is not None:
            return 0
        self.data.clear()
        self.messages.clear()
        self.used = 0
        return 1

    def delete(self) -> None:
        from emu.rtos_objects import _report_waiters
        self._alive(f"v{'Message' if self.is_message else 'Stream'}BufferDelete")
        waiting = _Waiting(self.tasks_waiting)
        _report_waiters(self, f"v{'Message' if self.is_message else 'Stream'}BufferDelete",
                        waiting)
        self.deleted = True


class _Waiting:
    """A wait-list view of a stream buffer's reader and writer (for the deletion report)."""

    def __init__(self, tasks: list) -> None:
        self.tasks = tasks


def _bytes(k: Any, data: Any, length: int, what: str) -> bytes:
    if isinstance(data, str):
        data = data.encode()
    if not isinstance(data, (bytes, bytearray, memoryview)):
        k._misuse(f"{what}: data must be bytes, not {type(data).__name__}")
    if length < 0 or length > len(data):
        k._misuse(f"{what}: length {length} but {len(data)} bytes of data")
    return bytes(data[:length])


def _store(k: Any, buf: Any, out: bytes, what: str) -> None:
    """Copy ``out`` into the caller's buffer: a bytearray (written in place) or a
    one-element list / object with ``.value``."""
    if isinstance(buf, bytearray):
        if len(buf) < len(out):
            buf.extend(bytes(len(out) - len(buf)))
        buf[:len(out)] = out
    elif isinstance(buf, list):
        buf[0] = out
    elif buf is not None:
        buf.value = out


def _sb(x: Any, what: str, message: bool | None = None) -> StreamBuffer:
    if x is None:
        current_kernel()._misuse(f"{what}: NULL handle")
    if message is not None and x.is_message != message:
        current_kernel()._misuse(f"{what} on {x.describe()}")
    return x


# ---------------------------------------------------------------------- stream buffers

def xStreamBufferCreate(xBufferSizeBytes: int, xTriggerLevelBytes: int) -> StreamBuffer:
    return StreamBuffer(current_kernel(), xBufferSizeBytes, xTriggerLevelBytes, False,
                        caller_site())


def xStreamBufferCreateStatic(xBufferSizeBytes: int, xTriggerLevelBytes: int,
                              pucStreamBufferStorageArea: Any,
                              pxStaticStreamBuffer: Any) -> StreamBuffer:
    sb = StreamBuffer(current_kernel(), xBufferSizeBytes, xTriggerLevelBytes, False,
                      caller_site())
    if pucStreamBufferStorageArea is None or pxStaticStreamBuffer is None:
        sb.k._misuse("xStreamBufferCreateStatic: NULL storage or buffer")
    sb.static = True
    return sb


def xStreamBufferSend(xStreamBuffer: StreamBuffer, pvTxData: Any, xDataLengthBytes: int,
                      xTicksToWait: int) -> int:
    return _sb(xStreamBuffer, "xStreamBufferSend").send(pvTxData, xDataLengthBytes,
                                                         xTicksToWait)


def xStreamBufferSendFromISR(xStreamBuffer: StreamBuffer, pvTxData: Any, xDataLengthBytes: int,
                             pxHigherPriorityTaskWoken: Any = None) -> int:
    return _sb(xStreamBuffer, "xStreamBufferSendFromISR").send(
        pvTxData, xDataLengthBytes, 0, pxHigherPriorityTaskWoken, isr=True)


def xStreamBufferReceive(xStreamBuffer: StreamBuffer, pvRxData: Any, xBufferLengthBytes: int,
                         xTicksToWait: int) -> int:
    return _sb(xStreamBuffer, "xStreamBufferReceive").receive(pvRxData, xBufferLengthBytes,
                                                               xTicksToWait)


def xStreamBufferReceiveFromISR(xStreamBuffer: StreamBuffer, pvRxData: Any,
                                xBufferLengthBytes: int,
                                pxHigherPriorityTaskWoken: Any = None) -> int:
    return _sb(xStreamBuffer, "xStreamBufferReceiveFromISR").receive(
        pvRxData, xBufferLengthBytes, 0, pxHigherPriorityTaskWoken, isr=True)


def xStreamBufferBytesAvailable(xStreamBuffer: StreamBuffer) -> int:
    return _sb(xStreamBuffer, "xStreamBufferBytesAvailable").used


def xStreamBufferSpacesAvailable(xStreamBuffer: StreamBuffer) -> int:
    return _sb(xStreamBuffer, "xStreamBufferSpacesAvailable").spaces()


def xStreamBufferIsEmpty(xStreamBuffer: StreamBuffer) -> int:
    return 1 if _sb(xStreamBuffer, "xStreamBufferIsEmpty").used == 0 else 0


def xStreamBufferIsFull(xStreamBuffer: StreamBuffer) -> int:
    sb = _sb(xStreamBuffer, "xStreamBufferIsFull")
    room = sbBYTES_TO_STORE_MESSAGE_LENGTH if sb.is_message else 0
    return 1 if sb.spaces() <= room else 0


def xStreamBufferReset(xStreamBuffer: StreamBuffer) -> int:
    return _sb(xStreamBuffer, "xStreamBufferReset").reset()


def xStreamBufferSetTriggerLevel(xStreamBuffer: StreamBuffer, xTriggerLevel: int) -> int:
    """pdTRUE and the new level (0 means 1), or pdFALSE if it exceeds the size."""
    sb = _sb(xStreamBuffer, "xStreamBufferSetTriggerLevel", False)
    if xTriggerLevel > sb.size:
        return 0
    sb.trigger = max(1, int(xTriggerLevel))
    return 1


def vStreamBufferDelete(xStreamBuffer: StreamBuffer) -> None:
    _sb(xStreamBuffer, "vStreamBufferDelete").delete()


# ---------------------------------------------------------------------- message buffers

def xMessageBufferCreate(xBufferSizeBytes: int) -> StreamBuffer:
    return StreamBuffer(current_kernel(), xBufferSizeBytes, 0, True, caller_site())


def xMessageBufferCreateStatic(xBufferSizeBytes: int, pucMessageBufferStorageArea: Any,
                               pxStaticMessageBuffer: Any) -> StreamBuffer:
    mb = StreamBuffer(current_kernel(), xBufferSizeBytes, 0, True, caller_site())
    if pucMessageBufferStorageArea is None or pxStaticMessageBuffer is None:
        mb.k._misuse("xMessageBufferCreateStatic: NULL storage or buffer")
    mb.static = True
    return mb


def xMessageBufferSend(xMessageBuffer: StreamBuffer, pvTxData: Any, xDataLengthBytes: int,
                       xTicksToWait: int) -> int:
    """The message length, or 0 if it did not fit in time (a message is written whole)."""
    return _sb(xMessageBuffer, "xMessageBufferSend", True).send(pvTxData, xDataLengthBytes,
                                                                 xTicksToWait)


def xMessageBufferSendFromISR(xMessageBuffer: StreamBuffer, pvTxData: Any,
                              xDataLengthBytes: int,
                              pxHigherPriorityTaskWoken: Any = None) -> int:
    return _sb(xMessageBuffer, "xMessageBufferSendFromISR", True).send(
        pvTxData, xDataLengthBytes, 0, pxHigherPriorityTaskWoken, isr=True)


def xMessageBufferReceive(xMessageBuffer: StreamBuffer, pvRxData: Any,
                          xBufferLengthBytes: int, xTicksToWait: int) -> int:
    """The next message's length, or 0 (none in time, or ``pvRxData`` too small: it stays)."""
    return _sb(xMessageBuffer, "xMessageBufferReceive", True).receive(
        pvRxData, xBufferLengthBytes, xTicksToWait)


def xMessageBufferReceiveFromISR(xMessageBuffer: StreamBuffer, pvRxData: Any,
                                 xBufferLengthBytes: int,
                                 pxHigherPriorityTaskWoken: Any = None) -> int:
    return _sb(xMessageBuffer, "xMessageBufferReceiveFromISR", True).receive(
        pvRxData, xBufferLengthBytes, 0, pxHigherPriorityTaskWoken, isr=True)


def xMessageBufferNextLengthBytes(xMessageBuffer: StreamBuffer) -> int:
    mb = _sb(xMessageBuffer, "xMessageBufferNextLengthBytes", True)
    return len(mb.messages[0]) if mb.messages else 0


def xMessageBufferSpacesAvailable(xMessageBuffer: StreamBuffer) -> int:
    """Free bytes, the 4-byte length of the next message included."""
    return _sb(xMessageBuffer, "xMessageBufferSpacesAvailable", True).spaces()


def xMessageBufferIsEmpty(xMessageBuffer: StreamBuffer) -> int:
    return xStreamBufferIsEmpty(_sb(xMessageBuffer, "xMessageBufferIsEmpty", True))


def xMessageBufferIsFull(xMessageBuffer: StreamBuffer) -> int:
    return xStreamBufferIsFull(_sb(xMessageBuffer, "xMessageBufferIsFull", True))


def xMessageBufferReset(xMessageBuffer: StreamBuffer) -> int:
    return _sb(xMessageBuffer, "xMessageBufferReset", True).reset()


def vMessageBufferDelete(xMessageBuffer: StreamBuffer) -> None:
    _sb(xMessageBuffer, "vMessageBufferDelete", True).delete()
