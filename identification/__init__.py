"""rths.identification: the transfer system's model from measured data (used by control and analysis).

``frequency_response``  H1 estimates with coherence, sine responses, equivalent delay
``siso``                one actuator: excitation signals, rational fits, the identified model
``mimo``                several coupled actuators: excitation, the transfer matrix and its model
``rational_fit``        vector fitting with common poles, state-space realisation, balanced truncation
"""
