"""A real TCP proxy for the integration tests that slows what clients send: every
connection's bytes towards the service pass at most `rate` bytes per second (answers pass
at full speed), so that an upload through it takes as long as a slow network makes it.
It records each burst of sending (bytes, seconds; a pause of GAP_S ends a burst): one
upload each, as requests on a kept-alive connection are apart."""

import socket
import threading
import time

CHUNK = 4096
GAP_S = 0.5


class ThrottleProxy:
    def __init__(self, upstream_port, rate):
        self.upstream = ("127.0.0.1", upstream_port)
        self.rate = float(rate)
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(64)
        self.port = self.sock.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self.sent = []            # [bytes, seconds] per burst
        self.closed = False
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while not self.closed:
            try:
                down, _ = self.sock.accept()
            except OSError:
                return
            try:
                up = socket.create_connection(self.upstream)
            except OSError:
                down.close()
                continue
            threading.Thread(target=self._pump, args=(down, up, True), daemon=True).start()
            threading.Thread(target=self._pump, args=(up, down, None), daemon=True).start()

    def _pump(self, src, dst, slow):
        record, t0, last = None, 0.0, 0.0
        try:
            while chunk := src.recv(CHUNK):
                if slow:
                    now = time.monotonic()
                    if record is None or now - last > GAP_S:
                        record, t0 = [0, 0.0], now
                        self.sent.append(record)
                    time.sleep(len(chunk) / self.rate)
                    last = time.monotonic()
                    record[0] += len(chunk)
                    record[1] = last - t0
                dst.sendall(chunk)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                s.close()

    def longest_upload(self):
        """(bytes, seconds) of the longest burst."""
        return tuple(max(self.sent, key=lambda r: r[1], default=(0, 0.0)))

    def close(self):
        self.closed = True
        self.sock.close()
