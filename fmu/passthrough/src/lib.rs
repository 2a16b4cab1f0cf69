//! Benchmark support: a minimal pass-through FMI 2.0 Co-Simulation FMU written in C
//! (`src/passthrough.c`: inputs `q[1..2]`, outputs `tau[1..2] = q`, direct feedthrough),
//! compiled by the build script in the same build as the benchmark that uses it as its
//! baseline, and packed into a `.fmu` by [`write_fmu`].

use std::io::Write;
use std::path::Path;

/// `modelIdentifier`, and the name of the shared library.
pub const MODEL_IDENTIFIER: &str = "Passthrough";

/// The shared library the build script compiled.
pub const SHARED_LIBRARY: &str = concat!(env!("OUT_DIR"), "/Passthrough.so");

/// `modelDescription.xml` of the pass-through FMU.
pub const MODEL_DESCRIPTION: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Passthrough" guid="{6f0f5a2e-0d3c-4f1e-9a51-70617373746872}"
  description="tau = q: a minimal pass-through FMU, the baseline of fmu/benches/dostep.rs"
  generationTool="ofpid-fmu-passthrough" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Passthrough" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>
  <ModelVariables>
    <ScalarVariable name="q[1]" valueReference="0" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="q[2]" valueReference="1" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="tau[1]" valueReference="2" causality="output" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="tau[2]" valueReference="3" causality="output" variability="continuous"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies="1"/>
      <Unknown index="4" dependencies="2"/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"#;

/// Writes the packed FMU (`modelDescription.xml`, `binaries/linux64/Passthrough.so`) to
/// `path`.
pub fn write_fmu(path: &Path) -> std::io::Result<()> {
    let so = std::fs::read(SHARED_LIBRARY)?;
    let mut zip = zip::ZipWriter::new(std::fs::File::create(path)?);
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .unix_permissions(0o755);
    zip.start_file("modelDescription.xml", opts)
        .map_err(std::io::Error::other)?;
    zip.write_all(MODEL_DESCRIPTION.as_bytes())?;
    zip.start_file(format!("binaries/linux64/{MODEL_IDENTIFIER}.so"), opts)
        .map_err(std::io::Error::other)?;
    zip.write_all(&so)?;
    zip.finish().map_err(std::io::Error::other)?;
    Ok(())
}
