"""The worker: jobs run off the owner's thread, outcomes handed back to their own handlers."""

import threading

from fumsnake_dynamics.worker import Worker


def run_all(worker, woken, n):
    for _ in range(n):
        assert woken.acquire(timeout=5.0)
    worker.take_results()


def test_results_and_errors_go_to_their_handlers_on_the_owners_thread():
    woken = threading.Semaphore(0)
    contexts = []
    worker = Worker(lambda: contexts.append(threading.current_thread().name) or 'ctx',
                    wake=woken.release)
    got, errors, threads = [], [], []

    def job(context, x):
        threads.append(threading.current_thread().name)
        return context, x * 2

    def broken(context):
        raise RuntimeError('the model failed')

    try:
        worker.submit(job, 21, on_result=got.append, on_error=errors.append)
        worker.submit(broken, on_result=got.append, on_error=errors.append)
        worker.submit(job, 1, on_result=got.append, on_error=errors.append)
        assert got == [] and errors == []          # nothing is called before take_results
        run_all(worker, woken, 3)
    finally:
        worker.shutdown()
    assert got == [('ctx', 42), ('ctx', 2)]        # in order, the context made once
    assert [str(e) for e in errors] == ['the model failed']
    assert len(contexts) == 1 and contexts[0] != threading.current_thread().name
    assert set(threads) == {contexts[0]}


def test_take_results_with_nothing_waiting_returns():
    worker = Worker(object, wake=lambda: None)
    worker.take_results()
    worker.shutdown()
