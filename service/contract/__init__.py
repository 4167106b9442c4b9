"""What the API promises and accepts, as data: the request and response models of the routes
(schemas.py), the summary contract that the finish route checks a worker's summary against
and that every reader of a stored summary goes through (summary_check.py), and the job
states (states.py: one enum, the same strings in the database, the API and the command
line); spec_bytes.py, what a spec takes when stored (pure arithmetic).

It may import pydantic, the HTTP plumbing's JSON checks and the job states of the models;
never the routes, the pages, the queue or the database. states.py imports nothing, so that
the command line's client side knows the states without the models or the database.
"""
