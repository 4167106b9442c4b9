"""wetdem's service side: the FastAPI app, the job queue and the `wetdem` command line.

Imports `engine`, never `worker` (design.md). For now it holds the command line.
"""
