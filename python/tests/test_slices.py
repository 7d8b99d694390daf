"""Slice samples read through real iceoryx2 services: a reader takes exactly the elements sent.

iceoryx2 0.10's Python `Slice` of a received sample reports its length in bytes, not its element
count; a reader sized by it reads past the sample. These publish a known number of elements on a
run's services of their own and check that every reader of the package sees exactly those.
"""

import ctypes
import os
import unittest

import iceoryx2 as iox2

from encircle import domain as d
from encircle import payloads as p


def run_id(tag: str) -> str:
    return f"t-py-{tag}-{os.getpid()}"


class Cleanup:
    """Removes a test domain's files (its /dev/shm files and its run directory)."""

    def __init__(self, key: str):
        self.key = key

    def __call__(self):
        prefix = d.prefix_for(self.key)
        for name in os.listdir(d.SHM_DIR):
            if name.startswith(prefix):
                try:
                    os.unlink(os.path.join(d.SHM_DIR, name))
                except FileNotFoundError:
                    pass
        directory = d.run_dir(self.key)
        for root, dirs, files in os.walk(directory, topdown=False):
            for f in files:
                os.unlink(os.path.join(root, f))
            for sub in dirs:
                os.rmdir(os.path.join(root, sub))
        if os.path.isdir(directory):
            os.rmdir(directory)


class SliceReadersTest(unittest.TestCase):
    def test_read_setpoints_takes_the_setpoints_sent_and_no_more(self):
        key = run_id("sp")
        self.addCleanup(Cleanup(key))
        params = d.ServiceParams(n=4, lockstep=True, batch=2)
        node = d.create_node(key, "slice-test")
        service = d.open_setpoint(node, key, params, 0)
        sub = service.subscriber_builder().buffer_size(d.RECORDER_BUFFER).create()
        pub = service.publisher_builder().initial_max_slice_len(2).create()
        for count in (1, 2):
            sample = pub.loan_slice_uninit(count)
            for j in range(count):
                sp = p.Setpoint(uav=j, tick=7, seq=count * 10 + j)
                ctypes.memmove(sample.payload().as_ptr() + j * ctypes.sizeof(p.Setpoint),
                               ctypes.addressof(sp), ctypes.sizeof(sp))
            sample.assume_init().send()
        got = []
        while (sample := sub.receive()) is not None:
            got.append([(sp.uav, sp.seq) for sp in d.read_setpoints(sample)])
            sample.delete()
        self.assertEqual(got, [[(0, 10)], [(0, 20), (1, 21)]])

    def test_a_state_sample_is_read_with_its_n_entries_by_copy_and_in_place(self):
        key = run_id("st")
        self.addCleanup(Cleanup(key))
        params = d.ServiceParams(n=3, lockstep=True)
        node = d.create_node(key, "slice-test")
        state, _event = d.open_state(node, key, params)
        sub = state.subscriber_builder().buffer_size(d.RECORDER_BUFFER).create()
        pub = state.publisher_builder().initial_max_slice_len(3).create()
        sample = pub.loan_slice_uninit(3)
        entries = (p.UavState * 3).from_address(sample.payload().as_ptr())
        for i in range(3):
            entries[i] = p.UavState(x=float(i), stamp_tick=5, flags=p.flags.ACTIVE)
        head = sample.user_header().contents
        head.tick, head.n = 5, 3
        sample.assume_init().send()
        received = sub.receive()
        try:
            for read in (p.SwarmState.copy_of, p.SwarmState.view_of):
                s = read(received)
                self.assertEqual(len(s.uavs), 3, read.__name__)
                self.assertEqual([u.x for u in s.uavs], [0.0, 1.0, 2.0])
                self.assertEqual((s.tick, s.n), (5, 3))
        finally:
            received.delete()


class FakeSlice:
    """A received slice as iceoryx2 0.10 gives it: `len()` in bytes."""

    def __init__(self, array):
        self.array = array

    def len(self):
        return ctypes.sizeof(self.array)

    def as_ptr(self):
        return ctypes.addressof(self.array)


class FakeHeader:
    def __init__(self, count):
        self.number_of_elements = count


class FakeSample:
    def __init__(self, array, count):
        self._payload, self.header = FakeSlice(array), FakeHeader(count)

    def payload(self):
        return self._payload


class SliceCountTest(unittest.TestCase):
    def test_the_count_is_the_headers_and_one_beyond_the_payload_is_refused(self):
        two = (p.Setpoint * 2)(p.Setpoint(uav=1), p.Setpoint(uav=2))
        self.assertEqual([sp.uav for sp in d.read_setpoints(FakeSample(two, 2))], [1, 2])
        self.assertEqual([sp.uav for sp in d.read_setpoints(FakeSample(two, 1))], [1])
        with self.assertRaises(p.SliceOverrun):
            d.read_setpoints(FakeSample(two, 2 * ctypes.sizeof(p.Setpoint) + 1))


if __name__ == "__main__":
    unittest.main()
