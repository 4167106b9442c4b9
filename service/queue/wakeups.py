"""Waking long-poll claims (POST /v1/worker/claim with "wait_s"), in one service process.

A waiting claim holds no thread: it awaits an asyncio condition, per engine identity,
woken when a job of that identity may have become claimable. Who wakes it: on
PostgreSQL a LISTEN on `wetdem_claimable` (the jobs_claimable trigger of migration 0011
NOTIFYs the engine identity whenever a job becomes queued, in any service process); on
both databases a re-check every `recheck_s` (1 s) — one read per engine identity that
claims wait for, not one per waiting claim — which sees jobs queued by other processes
on the same SQLite file and leases that expired. Started on first use, in the loop
serving the requests."""

import asyncio

from sqlalchemy.engine import make_url

from .claims import claimable_engines

CHANNEL = "wetdem_claimable"


class ClaimWakeups:
    def __init__(self, database, recheck_s=1.0, take_expired=lambda: True):
        """database: a function giving the service's Database (made at start-up)."""
        self.database, self.recheck_s, self.take_expired = database, recheck_s, take_expired
        self.waiting: dict[str, int] = {}     # engine identity → claims waiting
        self.gen: dict[str, int] = {}         # engine identity → wake-ups so far
        self.cond = None
        self.tasks = []

    def seen(self, engine):
        """Take before a claim attempt; wait(engine, seen) then misses no wake-up."""
        return self.gen.get(engine, 0)

    async def wait(self, engine, seen, timeout):
        """Until a wake-up for `engine` after `seen`, or `timeout` seconds."""
        self._start()
        self.waiting[engine] = self.waiting.get(engine, 0) + 1
        try:
            async with self.cond:
                await asyncio.wait_for(
                    self.cond.wait_for(lambda: self.gen.get(engine, 0) != seen), timeout)
        except asyncio.TimeoutError:
            pass
        finally:
            self.waiting[engine] -= 1
            if not self.waiting[engine]:
                del self.waiting[engine]

    async def wake(self, engines=None):
        """Wake the claims waiting for these engine identities (None: all)."""
        if self.cond is None:
            return
        async with self.cond:
            for e in list(self.waiting) if engines is None else engines:
                self.gen[e] = self.gen.get(e, 0) + 1
            self.cond.notify_all()

    def _start(self):
        if self.cond is None:
            self.cond = asyncio.Condition()
        if not self.tasks:
            loop = asyncio.get_running_loop()
            self.tasks.append(loop.create_task(self._recheck()))
            url = self.database().url
            if url.startswith("postgresql"):
                self.tasks.append(loop.create_task(self._listen(url)))

    async def close(self):
        for t in self.tasks:
            t.cancel()
        for t in self.tasks:
            try:
                await t
            except BaseException:
                pass
        self.tasks = []

    async def _recheck(self):
        while True:
            await asyncio.sleep(self.recheck_s)
            engines = list(self.waiting)
            if not engines:
                continue
            try:
                found = await asyncio.to_thread(self._probe, engines)
            except Exception:   # the database may be briefly unavailable
                continue
            if found:
                await self.wake(found)

    def _probe(self, engines):
        with self.database().read() as conn:
            return claimable_engines(conn, engines, self.take_expired())

    async def _listen(self, url):
        import psycopg

        dsn = make_url(url).set(drivername="postgresql").render_as_string(
            hide_password=False)
        while True:
            try:
                async with await psycopg.AsyncConnection.connect(
                        dsn, autocommit=True) as conn:
                    await conn.execute(f"LISTEN {CHANNEL}")
                    await self.wake()     # what was queued while not listening
                    async for n in conn.notifies():
                        await self.wake([n.payload] if n.payload else None)
            except asyncio.CancelledError:
                raise
            except Exception:   # the database restarts: listen again
                await asyncio.sleep(self.recheck_s)
