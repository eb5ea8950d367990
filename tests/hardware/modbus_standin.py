"""pymodbus's own Modbus TCP server on 127.0.0.1, as a belt drive whose registers the tests read.

Test helper, not shipped. The server is the library's (``pymodbus.server.ModbusTcpServer``), run on its own
asyncio loop in a thread, with one simulated device of plain holding registers. The tests read and write
them with a pymodbus client of their own, as a second master on the drive would.
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time

from pymodbus.client import ModbusTcpClient
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class ModbusDrive:
    """A Modbus TCP server with ``registers`` holding registers on device ``device_id``. A context manager."""

    def __init__(self, device_id: int = 1, registers: int = 16) -> None:
        self.port = free_port()
        self.device_id = device_id
        self._device = SimDevice(
            id=device_id, simdata=[SimData(0, count=registers, values=0, datatype=DataType.REGISTERS)]
        )
        self._probe: ModbusTcpClient | None = None
        self._loop = asyncio.new_event_loop()
        self._server: ModbusTcpServer | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        async def serve() -> None:  # the server must be made on the loop that runs it
            self._server = ModbusTcpServer(self._device, address=("127.0.0.1", self.port))
            await self._server.serve_forever()

        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(serve())

    def _client(self) -> ModbusTcpClient:
        if self._probe is None:
            self._probe = ModbusTcpClient("127.0.0.1", port=self.port, timeout=2.0)
            assert self._probe.connect()
        return self._probe

    def register(self, address: int) -> int:
        """A holding register's value, read over the wire by a client of the test's own."""
        reply = self._client().read_holding_registers(address, count=1, device_id=self.device_id)
        assert not reply.isError(), reply
        return int(reply.registers[0])

    def set_register(self, address: int, value: int) -> None:
        """Write a register as the drive itself would (its actual speed)."""
        assert not self._client().write_register(address, value, device_id=self.device_id).isError()

    def __enter__(self) -> ModbusDrive:
        self._thread.start()
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", self.port)) == 0:
                    return self
            time.sleep(0.02)
        raise RuntimeError("the pymodbus server did not start")

    def __exit__(self, *exc_info: object) -> None:
        if self._probe is not None:
            self._probe.close()
        assert self._server is not None
        asyncio.run_coroutine_threadsafe(self._server.shutdown(), self._loop).result(timeout=5.0)
        self._thread.join(timeout=5.0)
