"""wetdem's service side: the FastAPI app, the job queue and the `wetdem` command line.

Imports `engine`, never `worker` (README "Layout"). By role: http/ (the plumbing beneath the
routes), routes/ (the JSON API), web/ (the pages), sweeps/ (the sweep logic), queue/ (the
only SQL about jobs), client/ (HTTP only) and cli/ (`wetdem`); beside them the app, the
server, the settings, the database and its models, the job states, the schemas and the
reads shared by the routes and the pages.
"""
