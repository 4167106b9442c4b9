"""The sweep logic: expansion of a base spec and its axes into experiments (expansion.py),
cron schedules that submit sweep templates (schedules.py), the work budget with the
settings' limits (budget_check.py), tidy rows of a sweep's results and their aggregates
(tidy.py) and the sweep summary table (table.py).

It may import the engine (specs, budget, replicate statistics), the queue and the request
schemas; never the routes, the pages or the HTTP plumbing.
"""
