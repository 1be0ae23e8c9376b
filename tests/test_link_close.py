"""A command written just before close() still reaches the robot: a terminal that shuts down
queues its ESTOP and closes the link at once (app/window.py, Ctrl+C / SIGTERM)."""
import socket

from linksupport import CollectingSink, wait_for

from backend.links import LinkState, open_link


def test_last_write_before_close_is_sent():
    with socket.create_server(("127.0.0.1", 0)) as server:
        server.settimeout(5.0)
        port = server.getsockname()[1]
        for attempt in range(20):  # the race is lost most of the time without the final send
            link = open_link(f"tcp://127.0.0.1:{port}")
            link.start(CollectingSink())
            conn, _ = server.accept()
            with conn:
                wait_for(lambda link=link: link.state is LinkState.CONNECTED, what="connected")
                link.write(b"last words %d" % attempt)
                link.close()
                conn.settimeout(5.0)
                received = b""
                while data := conn.recv(4096):
                    received += data
            assert received == b"last words %d" % attempt, attempt
