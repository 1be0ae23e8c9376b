"""backend.process.RemotePublisher: one status request per status-bar update, fresh after a
change (a stub stands in for the backend process)."""
from backend.process import RemotePublisher


class StubBackend:
    def __init__(self):
        self.calls = []
        self.status = {"recording": False, "path": None, "started": None, "size": 0, "error": None}

    def call(self, op, *args):
        self.calls.append(op)
        if op == "publisher_start_recording":
            self.status = {**self.status, "recording": True, "path": args[0], "started": 1.0,
                           "size": 10}
        return dict(self.status) if op == "publisher_status" else None


def test_status_reads_share_one_request_and_a_change_reads_afresh():
    backend = StubBackend()
    publisher = RemotePublisher(backend)
    status = (publisher.recording, publisher.path, publisher.error, publisher.size_bytes())
    assert status == (False, None, None, 0)
    assert backend.calls.count("publisher_status") == 1
    publisher.start_recording("/tmp/x.mcap")
    assert publisher.recording and publisher.size_bytes() == 10
    assert str(publisher.path) == "/tmp/x.mcap"
    assert backend.calls.count("publisher_status") == 2
