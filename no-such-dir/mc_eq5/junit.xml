<?xml version='1.0' encoding='UTF-8'?>
<testsuites name="mc_eq5" tests="8" failures="8" errors="0" skipped="0">
  <testsuite name="mc_eq5" tests="8" failures="8" errors="0" skipped="0" time="0.000">
    <testcase classname="mc_eq5.run0" name="run" time="0.000">
      <failure message="FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file&#10;Traceback (most recent call last):&#10;  File &quot;/work/main/harness/studies/sandbox.py&quot;, line 333, in _main&#10;    _write(proto_out, (&quot;ok&quot;, fn(runner, *args)))&#10;                             ~~^^^^^^^^^^^^^^^&#10;  File &quot;/work/main/harness/studies/montecarlo.py&quot;, line 278, in run_ids&#10;    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):&#10;                                        ~~~~~~~~~^^^^^" type="VerificationFailure">FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
Traceback (most recent call last):
  File "/work/main/harness/studies/sandbox.py", line 333, in _main
    _write(proto_out, ("ok", fn(runner, *args)))
                             ~~^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 278, in run_ids
    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):
                                        ~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 286, in run_chunk
    return [run_sample(runner, spec, row, overrides) for row in rows]
            ~~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
harness.base.errors.FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
</failure>
    </testcase>
    <testcase classname="mc_eq5.run0" name="energy_balance" time="0.000">
      <failure message="FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file&#10;Traceback (most recent call last):&#10;  File &quot;/work/main/harness/studies/sandbox.py&quot;, line 333, in _main&#10;    _write(proto_out, (&quot;ok&quot;, fn(runner, *args)))&#10;                             ~~^^^^^^^^^^^^^^^&#10;  File &quot;/work/main/harness/studies/montecarlo.py&quot;, line 278, in run_ids&#10;    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):&#10;                                        ~~~~~~~~~^^^^^" type="VerificationFailure">FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
Traceback (most recent call last):
  File "/work/main/harness/studies/sandbox.py", line 333, in _main
    _write(proto_out, ("ok", fn(runner, *args)))
                             ~~^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 278, in run_ids
    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):
                                        ~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 286, in run_chunk
    return [run_sample(runner, spec, row, overrides) for row in rows]
            ~~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
harness.base.errors.FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
</failure>
    </testcase>
    <testcase classname="mc_eq5.run0" name="lyapunov" time="0.000">
      <failure message="FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file&#10;Traceback (most recent call last):&#10;  File &quot;/work/main/harness/studies/sandbox.py&quot;, line 333, in _main&#10;    _write(proto_out, (&quot;ok&quot;, fn(runner, *args)))&#10;                             ~~^^^^^^^^^^^^^^^&#10;  File &quot;/work/main/harness/studies/montecarlo.py&quot;, line 278, in run_ids&#10;    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):&#10;                                        ~~~~~~~~~^^^^^" type="VerificationFailure">FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
Traceback (most recent call last):
  File "/work/main/harness/studies/sandbox.py", line 333, in _main
    _write(proto_out, ("ok", fn(runner, *args)))
                             ~~^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 278, in run_ids
    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):
                                        ~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 286, in run_chunk
    return [run_sample(runner, spec, row, overrides) for row in rows]
            ~~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
harness.base.errors.FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
</failure>
    </testcase>
    <testcase classname="mc_eq5.run0" name="m1" time="0.000">
      <failure message="FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file&#10;Traceback (most recent call last):&#10;  File &quot;/work/main/harness/studies/sandbox.py&quot;, line 333, in _main&#10;    _write(proto_out, (&quot;ok&quot;, fn(runner, *args)))&#10;                             ~~^^^^^^^^^^^^^^^&#10;  File &quot;/work/main/harness/studies/montecarlo.py&quot;, line 278, in run_ids&#10;    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):&#10;                                        ~~~~~~~~~^^^^^" type="VerificationFailure">FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
Traceback (most recent call last):
  File "/work/main/harness/studies/sandbox.py", line 333, in _main
    _write(proto_out, ("ok", fn(runner, *args)))
                             ~~^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 278, in run_ids
    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):
                                        ~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 286, in run_chunk
    return [run_sample(runner, spec, row, overrides) for row in rows]
            ~~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
harness.base.errors.FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
</failure>
    </testcase>
    <testcase classname="mc_eq5.run0" name="constraint" time="0.000">
      <failure message="FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file&#10;Traceback (most recent call last):&#10;  File &quot;/work/main/harness/studies/sandbox.py&quot;, line 333, in _main&#10;    _write(proto_out, (&quot;ok&quot;, fn(runner, *args)))&#10;                             ~~^^^^^^^^^^^^^^^&#10;  File &quot;/work/main/harness/studies/montecarlo.py&quot;, line 278, in run_ids&#10;    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):&#10;                                        ~~~~~~~~~^^^^^" type="VerificationFailure">FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
Traceback (most recent call last):
  File "/work/main/harness/studies/sandbox.py", line 333, in _main
    _write(proto_out, ("ok", fn(runner, *args)))
                             ~~^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 278, in run_ids
    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):
                                        ~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 286, in run_chunk
    return [run_sample(runner, spec, row, overrides) for row in rows]
            ~~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
harness.base.errors.FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
</failure>
    </testcase>
    <testcase classname="mc_eq5.run0" name="contact" time="0.000">
      <failure message="FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file&#10;Traceback (most recent call last):&#10;  File &quot;/work/main/harness/studies/sandbox.py&quot;, line 333, in _main&#10;    _write(proto_out, (&quot;ok&quot;, fn(runner, *args)))&#10;                             ~~^^^^^^^^^^^^^^^&#10;  File &quot;/work/main/harness/studies/montecarlo.py&quot;, line 278, in run_ids&#10;    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):&#10;                                        ~~~~~~~~~^^^^^" type="VerificationFailure">FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
Traceback (most recent call last):
  File "/work/main/harness/studies/sandbox.py", line 333, in _main
    _write(proto_out, ("ok", fn(runner, *args)))
                             ~~^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 278, in run_ids
    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):
                                        ~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 286, in run_chunk
    return [run_sample(runner, spec, row, overrides) for row in rows]
            ~~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
harness.base.errors.FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
</failure>
    </testcase>
    <testcase classname="mc_eq5.run0" name="nullspace" time="0.000">
      <failure message="FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file&#10;Traceback (most recent call last):&#10;  File &quot;/work/main/harness/studies/sandbox.py&quot;, line 333, in _main&#10;    _write(proto_out, (&quot;ok&quot;, fn(runner, *args)))&#10;                             ~~^^^^^^^^^^^^^^^&#10;  File &quot;/work/main/harness/studies/montecarlo.py&quot;, line 278, in run_ids&#10;    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):&#10;                                        ~~~~~~~~~^^^^^" type="VerificationFailure">FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
Traceback (most recent call last):
  File "/work/main/harness/studies/sandbox.py", line 333, in _main
    _write(proto_out, ("ok", fn(runner, *args)))
                             ~~^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 278, in run_ids
    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):
                                        ~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 286, in run_chunk
    return [run_sample(runner, spec, row, overrides) for row in rows]
            ~~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
harness.base.errors.FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
</failure>
    </testcase>
    <testcase classname="mc_eq5.run0" name="stability" time="0.000">
      <failure message="FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file&#10;Traceback (most recent call last):&#10;  File &quot;/work/main/harness/studies/sandbox.py&quot;, line 333, in _main&#10;    _write(proto_out, (&quot;ok&quot;, fn(runner, *args)))&#10;                             ~~^^^^^^^^^^^^^^^&#10;  File &quot;/work/main/harness/studies/montecarlo.py&quot;, line 278, in run_ids&#10;    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):&#10;                                        ~~~~~~~~~^^^^^" type="VerificationFailure">FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
Traceback (most recent call last):
  File "/work/main/harness/studies/sandbox.py", line 333, in _main
    _write(proto_out, ("ok", fn(runner, *args)))
                             ~~^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 278, in run_ids
    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):
                                        ~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
  File "/work/main/harness/studies/montecarlo.py", line 286, in run_chunk
    return [run_sample(runner, spec, row, overrides) for row in rows]
            ~~~~~~~~~~^^^^^^^^^^^^^^^^^^^^^^^^^^^^^^
harness.base.errors.FMUError: /work/main/no-such-dir/fmi2/HandwritingRobot.fmu: no such FMU file
</failure>
    </testcase>
  </testsuite>
</testsuites>