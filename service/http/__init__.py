"""The HTTP plumbing of the service, beneath every route: the pure-ASGI middleware (body
limits, the Host/token/Origin guard, JSON checks; jsonbody.py: depth, non-finite and
surrogate checks), access control (security.py: tokens, signed cookies, bind rules;
sessions.py: login sessions and the login limiter, in the database), the login form
(login.py), Idempotency-Key (idempotency.py), streamed and checked uploads (uploads.py;
provenance.py: an uploaded checkpoint's job and spec) and the error handlers (errors.py).

It may import the settings, the models and the database, and the page shell (web/layout.py)
for the login form; never the routes or the sweep logic.
"""
