"""scripts/profile_env_step.py's trace reading, on a synthetic trace in the profiler's trace-viewer layout."""
import gzip
import json

from tests.test_envs_jaco import _load_script


def _trace(path):
    events = [
        {"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/device:GPU:0"}},
        {"ph": "M", "name": "process_name", "pid": 2, "args": {"name": "/host:CPU"}},
        {"ph": "M", "name": "thread_name", "pid": 1, "tid": 10, "args": {"name": "Stream #14(Compute)"}},
        {"ph": "M", "name": "thread_name", "pid": 1, "tid": 11, "args": {"name": "XLA Ops"}},
        {"ph": "X", "name": "loop_dynamic_update_slice_fusion_3", "pid": 1, "tid": 10, "dur": 50.0},
        {"ph": "X", "name": "loop_dynamic_update_slice_fusion_41", "pid": 1, "tid": 10, "dur": 30.0},
        {"ph": "X", "name": "gemm_fusion_dot_general_849", "pid": 1, "tid": 10, "dur": 20.0},
        {"ph": "X", "name": "loop_dynamic_update_slice_fusion_3", "pid": 1, "tid": 11, "dur": 50.0},  # derived line
        {"ph": "X", "name": "python", "pid": 2, "tid": 1, "dur": 999.0},  # host
    ]
    with gzip.open(path, "wt") as f:
        json.dump({"traceEvents": events}, f)


def test_device_time_counts_gpu_stream_threads_only(tmp_path):
    script = _load_script("profile_env_step")
    _trace(tmp_path / "t.trace.json.gz")
    totals, per_thread = script.device_time_by_kernel(str(tmp_path / "t.trace.json.gz"))
    assert totals == {"loop_dynamic_update_slice_fusion_3": 50.0, "loop_dynamic_update_slice_fusion_41": 30.0,
                      "gemm_fusion_dot_general_849": 20.0}
    assert per_thread == {"/device:GPU:0 / Stream #14(Compute)": 100.0}
    families = script.by_family(totals)
    assert families == {"loop_dynamic_update_slice_fusion": (2, 80.0), "gemm_fusion_dot_general": (1, 20.0)}
    table = script.family_table({16: totals, 160: {k: 10 * v for k, v in totals.items()}}, steps=2, top=5)
    assert table[2] == "| `loop_dynamic_update_slice_fusion` | 2 | 0.040 (80.0%) | 0.400 (80.0%) |"
