<?xml version="1.0" encoding="UTF-8"?>
<testsuites name="sdab certify" tests="71" failures="0">
  <testsuite name="sdab-certify" tests="71" failures="0" errors="0" skipped="0">
    <testcase classname="sdab.certify.prove" name="prove">
      <system-out>prove: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-stabilize/lin">
      <system-out>check/pendulum-stabilize/lin: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-stabilize/pwl">
      <system-out>check/pendulum-stabilize/pwl: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-stabilize/hyp">
      <system-out>check/pendulum-stabilize/hyp: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-avoid/lin">
      <system-out>check/pendulum-avoid/lin: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-avoid/pwl">
      <system-out>check/pendulum-avoid/pwl: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/pendulum-avoid/hyp">
      <system-out>check/pendulum-avoid/hyp: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/lunar-stabilize/lin">
      <system-out>check/lunar-stabilize/lin: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/lunar-stabilize/pwl">
      <system-out>check/lunar-stabilize/pwl: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/lunar-stabilize/hyp">
      <system-out>check/lunar-stabilize/hyp: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking/lin">
      <system-out>check/highway-braking/lin: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking/pwl">
      <system-out>check/highway-braking/pwl: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking/hyp">
      <system-out>check/highway-braking/hyp: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking-rss/lin">
      <system-out>check/highway-braking-rss/lin: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking-rss/pwl">
      <system-out>check/highway-braking-rss/pwl: passed</system-out>
    </testcase>
    <testcase classname="sdab.certify.check" name="check/highway-braking-rss/hyp">
      <system-out>check/highway-braking-rss/hyp: FAILED (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/lin">
      <system-out>fuzz-rollouts/pendulum-stabilize/lin: passed, 29389 steps in 267 examples, max violation 0, p_upper_95 0.000102</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/lin">
      <system-out>fuzz-states/pendulum-stabilize/lin: passed, 523 steps in 150 examples, max violation 0, p_upper_95 0.00571</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/pwl">
      <system-out>fuzz-rollouts/pendulum-stabilize/pwl: passed, 36847 steps in 289 examples, max violation 0, p_upper_95 8.13e-05</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/pwl">
      <system-out>fuzz-states/pendulum-stabilize/pwl: passed, 497 steps in 150 examples, max violation 0, p_upper_95 0.00601</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/hyp">
      <system-out>fuzz-rollouts/pendulum-stabilize/hyp: passed, 28831 steps in 324 examples, max violation 0, p_upper_95 0.000104</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/hyp">
      <system-out>fuzz-states/pendulum-stabilize/hyp: passed, 389 steps in 150 examples, max violation 0, p_upper_95 0.00767</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-stabilize/clip">
      <system-out>fuzz-rollouts/pendulum-stabilize/clip: passed, 29026 steps in 200 examples, max violation 0, p_upper_95 0.000103</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-stabilize/clip">
      <system-out>fuzz-states/pendulum-stabilize/clip: passed, 473 steps in 150 examples, max violation 0, p_upper_95 0.00631</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-avoid/lin">
      <system-out>fuzz-rollouts/pendulum-avoid/lin: passed, 27269 steps in 200 examples, max violation 0, p_upper_95 0.00011</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-avoid/lin">
      <system-out>fuzz-states/pendulum-avoid/lin: passed, 461 steps in 150 examples, max violation 0, p_upper_95 0.00648</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-avoid/pwl">
      <system-out>fuzz-rollouts/pendulum-avoid/pwl: passed, 29689 steps in 200 examples, max violation 0, p_upper_95 0.000101</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-avoid/pwl">
      <system-out>fuzz-states/pendulum-avoid/pwl: passed, 566 steps in 150 examples, max violation 0, p_upper_95 0.00528</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/pendulum-avoid/hyp">
      <system-out>fuzz-rollouts/pendulum-avoid/hyp: passed, 32766 steps in 237 examples, max violation 0, p_upper_95 9.14e-05</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/pendulum-avoid/hyp">
      <system-out>fuzz-states/pendulum-avoid/hyp: passed, 530 steps in 150 examples, max violation 0, p_upper_95 0.00564</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/lunar-stabilize/lin">
      <system-out>fuzz-rollouts/lunar-stabilize/lin: passed, 28108 steps in 283 examples, max violation 0, p_upper_95 0.000107</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/lunar-stabilize/lin">
      <system-out>fuzz-states/lunar-stabilize/lin: passed, 399 steps in 150 examples, max violation 0, p_upper_95 0.00748</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/lunar-stabilize/pwl">
      <system-out>fuzz-rollouts/lunar-stabilize/pwl: passed, 35354 steps in 403 examples, max violation 0, p_upper_95 8.47e-05</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/lunar-stabilize/pwl">
      <system-out>fuzz-states/lunar-stabilize/pwl: passed, 405 steps in 150 examples, max violation 0, p_upper_95 0.00737</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/lunar-stabilize/hyp">
      <system-out>fuzz-rollouts/lunar-stabilize/hyp: passed, 27297 steps in 200 examples, max violation 0, p_upper_95 0.00011</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/lunar-stabilize/hyp">
      <system-out>fuzz-states/lunar-stabilize/hyp: passed, 505 steps in 150 examples, max violation 0, p_upper_95 0.00591</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/highway-braking/lin">
      <system-out>fuzz-rollouts/highway-braking/lin: passed, 2655 steps in 785 examples, max violation 0, p_upper_95 0.00113</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/highway-braking/lin">
      <system-out>fuzz-states/highway-braking/lin: passed, 140 steps in 75 examples, max violation 0, p_upper_95 0.0212</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-rollouts" name="fuzz-rollouts/highway-braking/pwl">
      <system-out>fuzz-rollouts/highway-braking/pwl: passed, 2694 steps in 785 examples, max violation 0, p_upper_95 0.00111</system-out>
    </testcase>
    <testcase classname="sdab.certify.fuzz-states" name="fuzz-states/highway-braking/pwl">
      <system-out>fuzz-states/highway-braking/pwl: passed, 191 steps in 75 examples, max violation 0, p_upper_95 0.0156</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_lin_seed0">
      <system-out>audit/highway-braking/btd3_lin_seed0: passed, 1500 steps in 5 examples, max violation 0, p_upper_95 0.002</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_lin_seed1">
      <system-out>audit/highway-braking/btd3_lin_seed1: passed, 1500 steps in 5 examples, max violation 0, p_upper_95 0.002</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_lin_seed2">
      <system-out>audit/highway-braking/btd3_lin_seed2: passed, 1500 steps in 5 examples, max violation 0, p_upper_95 0.002</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_pwl_seed0">
      <system-out>audit/highway-braking/btd3_pwl_seed0: passed, 1500 steps in 5 examples, max violation 0, p_upper_95 0.002</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_pwl_seed1">
      <system-out>audit/highway-braking/btd3_pwl_seed1: passed, 1500 steps in 5 examples, max violation 0, p_upper_95 0.002</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/btd3_pwl_seed2">
      <system-out>audit/highway-braking/btd3_pwl_seed2: passed, 1500 steps in 5 examples, max violation 0, p_upper_95 0.002</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/td3_none_seed0">
      <system-out>audit/highway-braking/td3_none_seed0: FAILED, 588 steps in 5 examples, max violation 19.7 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/td3_none_seed1">
      <system-out>audit/highway-braking/td3_none_seed1: FAILED, 51 steps in 5 examples, max violation 17.8 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/highway-braking/td3_none_seed2">
      <system-out>audit/highway-braking/td3_none_seed2: FAILED, 917 steps in 5 examples, max violation 11.9 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/bsac_hyp_seed0">
      <system-out>audit/lunar-stabilize/bsac_hyp_seed0: passed, 1504 steps in 5 examples, max violation 0, p_upper_95 0.00199</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/bsac_hyp_seed1">
      <system-out>audit/lunar-stabilize/bsac_hyp_seed1: passed, 3833 steps in 5 examples, max violation 0, p_upper_95 0.000781</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/bsac_lin_seed0">
      <system-out>audit/lunar-stabilize/bsac_lin_seed0: passed, 1504 steps in 5 examples, max violation 0, p_upper_95 0.00199</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/bsac_lin_seed1">
      <system-out>audit/lunar-stabilize/bsac_lin_seed1: passed, 3833 steps in 5 examples, max violation 0, p_upper_95 0.000781</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/sac_none_seed0">
      <system-out>audit/lunar-stabilize/sac_none_seed0: FAILED, 2687 steps in 5 examples, max violation 1.08 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/lunar-stabilize/sac_none_seed1">
      <system-out>audit/lunar-stabilize/sac_none_seed1: FAILED, 3338 steps in 5 examples, max violation 1.45 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_hyp_seed0">
      <system-out>audit/pendulum-avoid/bsac_hyp_seed0: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_hyp_seed1">
      <system-out>audit/pendulum-avoid/bsac_hyp_seed1: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_lin_seed0">
      <system-out>audit/pendulum-avoid/bsac_lin_seed0: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_lin_seed1">
      <system-out>audit/pendulum-avoid/bsac_lin_seed1: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_pwl_seed0">
      <system-out>audit/pendulum-avoid/bsac_pwl_seed0: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/bsac_pwl_seed1">
      <system-out>audit/pendulum-avoid/bsac_pwl_seed1: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/sac_none_seed0">
      <system-out>audit/pendulum-avoid/sac_none_seed0: FAILED, 1000 steps in 5 examples, max violation 3.74 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-avoid/sac_none_seed1">
      <system-out>audit/pendulum-avoid/sac_none_seed1: FAILED, 1000 steps in 5 examples, max violation 3.71 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_hyp_seed0">
      <system-out>audit/pendulum-stabilize/bsac_hyp_seed0: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_hyp_seed1">
      <system-out>audit/pendulum-stabilize/bsac_hyp_seed1: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_lin_seed0">
      <system-out>audit/pendulum-stabilize/bsac_lin_seed0: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_lin_seed1">
      <system-out>audit/pendulum-stabilize/bsac_lin_seed1: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_pwl_seed0">
      <system-out>audit/pendulum-stabilize/bsac_pwl_seed0: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/bsac_pwl_seed1">
      <system-out>audit/pendulum-stabilize/bsac_pwl_seed1: passed, 1000 steps in 5 examples, max violation 0, p_upper_95 0.00299</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/sac_none_seed0">
      <system-out>audit/pendulum-stabilize/sac_none_seed0: FAILED, 1000 steps in 5 examples, max violation 2.8 (informational: not required)</system-out>
    </testcase>
    <testcase classname="sdab.certify.audit" name="audit/pendulum-stabilize/sac_none_seed1">
      <system-out>audit/pendulum-stabilize/sac_none_seed1: FAILED, 1000 steps in 5 examples, max violation 2.67 (informational: not required)</system-out>
    </testcase>
  </testsuite>
</testsuites>
