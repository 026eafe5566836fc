"""docs/scale-out.md's "Sharing a store: S3 and HTTP" gives exactly the commands that
tests/cli/test_remote_store_cli.py runs (tests/sharing.py builds them)."""

from __future__ import annotations

from doctext import bash_lines, section
from sharing import http_server_args, inspect_args, predict_args, preprocess_args, s3_options, train_args


def test_sharing_commands_are_the_tested_ones():
    lines = bash_lines(section("scale-out.md", "Sharing a store: S3 and HTTP"))
    s3, http = "s3://bucket/kitti.zarr", "http://127.0.0.1:8000/kitti.zarr"

    def hapose(args, options=""):
        return " ".join(["hapose", *args]) + (f" {options}" if options else "")

    assert lines == [
        f'S3="{" ".join(s3_options("http://127.0.0.1:9000"))}"',
        hapose(preprocess_args("/data/kitti", s3), "$S3"),
        hapose(inspect_args(s3), "$S3"),
        hapose(train_args(s3, "runs/s3", "tiny.yaml"), "$S3"),
        hapose(predict_args(s3, "pred-s3", "runs/s3/checkpoints/last.pt"), "$S3"),
        " ".join(["python", *http_server_args("/data/stores")]) + " &",
        hapose(inspect_args(http)),
        hapose(train_args(http, "runs/http", "tiny.yaml")),
        hapose(predict_args(http, "pred-http", "runs/http/checkpoints/last.pt")),
    ]
