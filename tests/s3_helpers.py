"""The S3-compatible server of the object-storage tests: the one at
WETDEM_TEST_S3_ENDPOINT (.ci/run starts moto's standalone server there; without it the
tests skip, unless WETDEM_REQUIRE_S3=1), a fresh bucket per module (the `bucket` fixture), and the service
environment that points a service at it with credentials only the service holds."""

import os
import secrets

import httpx
import pytest

REQUIRED = os.environ.get("WETDEM_REQUIRE_S3") == "1"
SECRET = "wetdem-test-secret-" + secrets.token_hex(8)   # must never reach a worker
KEY_ID = "WETDEMTESTKEY"
REGION = "us-east-1"


def endpoint():
    url = os.environ.get("WETDEM_TEST_S3_ENDPOINT")
    why = None
    if not url:
        why = "WETDEM_TEST_S3_ENDPOINT is not set"
    else:
        try:
            httpx.get(url, timeout=5.0)
        except httpx.TransportError as exc:
            why = f"no S3-compatible server at {url}: {type(exc).__name__}"
    if why:
        if REQUIRED:
            pytest.fail(f"{why}, and WETDEM_REQUIRE_S3=1")
        pytest.skip(why)
    return url


class Bucket:
    """A fresh bucket on the test server, read with the service's credentials."""

    def __init__(self, url):
        import boto3

        self.url = url
        self.name = "wetdem-" + secrets.token_hex(6)
        self.s3 = boto3.client("s3", endpoint_url=url, region_name=REGION,
                               aws_access_key_id=KEY_ID, aws_secret_access_key=SECRET)
        self.s3.create_bucket(Bucket=self.name)

    def env(self, prefix):
        """A service's environment: its storage URL, endpoint and credentials."""
        return {"WETDEM_STORAGE_URL": f"s3://{self.name}/{prefix}",
                "AWS_ENDPOINT_URL": self.url, "AWS_ACCESS_KEY_ID": KEY_ID,
                "AWS_SECRET_ACCESS_KEY": SECRET, "AWS_DEFAULT_REGION": REGION}

    def keys(self, prefix):
        pages = self.s3.get_paginator("list_objects_v2").paginate(Bucket=self.name,
                                                                   Prefix=prefix)
        return sorted(o["Key"] for p in pages for o in p.get("Contents", []))

    def head(self, key):
        return self.s3.head_object(Bucket=self.name, Key=key)

    def drop(self):
        for key in self.keys(""):
            self.s3.delete_object(Bucket=self.name, Key=key)
        self.s3.delete_bucket(Bucket=self.name)


@pytest.fixture(scope="module")
def bucket():
    b = Bucket(endpoint())
    yield b
    b.drop()
