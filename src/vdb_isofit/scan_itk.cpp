/// @file scan_itk.cpp
/// The formats ITK reads (NRRD, MetaImage, MINC, DICOM files and DICOM series through GDCM), turned into the project's RawScan in RAS (see scan_io.h for the frame, scan_grid.h for the grid).

#include "vdb_isofit/dicom_check.h"
#include "vdb_isofit/errors.h"
#include "vdb_isofit/printable.h"
#include "vdb_isofit/scan_bounds.h"
#include "vdb_isofit/scan_grid.h"
#include "vdb_isofit/scan_io.h"

#include <gdcmTrace.h>
#include <itkGDCMImageIO.h>
#include <itkGDCMSeriesFileNames.h>
#include <itkImage.h>
#include <itkImageFileReader.h>
#include <itkImageSeriesReader.h>
#include <itkMINCImageIO.h>
#include <itkMetaDataObject.h>
#include <itkMetaImageIO.h>
#include <itkNrrdImageIO.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <optional>
#include <regex>
#include <sstream>

#include <cstdio>
#include <cstring>
#include <unistd.h>

namespace vdb_isofit {

namespace {

using ImageF3 = itk::Image<float, 3>;

/// Text on one line, without trailing blanks.
std::string one_line(std::string d)
{
    std::replace(d.begin(), d.end(), '\n', ' ');
    std::replace(d.begin(), d.end(), '\r', ' ');
    while (!d.empty() && d.back() == ' ') d.pop_back();
    while (!d.empty() && d.front() == ' ') d.erase(d.begin());
    return d;
}

/// ITK's exceptions carry file and line of ITK's sources and "ITK ERROR: Class(0x55d...): "; the user
/// needs only the description.
std::string itk_reason(const itk::ExceptionObject& e)
{
    static const std::regex prefix("ITK ERROR: [A-Za-z0-9_:]+\\(0x[0-9a-fA-F]+\\): ");
    return one_line(std::regex_replace(std::string(e.GetDescription()), prefix, ""));
}

/// The libraries under ITK print on their own: ITK's output window (itkWarningMacro, e.g. the series
/// reader's "missing slices" warning), GDCM's gdcm::Trace (e.g. "Incomplete Pixel Data found, use file at
/// own risk"), MetaIO on std::cerr (e.g. "M_ReadElementsData: data not read completely", after which ITK
/// returns the partial image without an error), libminc's log (e.g. "Unable to open file"). vdb_isofit's
/// library never prints (its caller decides), so while one ITK read runs, this turns ITK's warnings and
/// libminc's log off and sends GDCM's and MetaIO's messages into a buffer, which the readers turn into
/// the InputError where a message means the data are incomplete. libminc 2.4 cannot be silenced through
/// its API (milog_set_verbosity sets the MINC-1 log level, but every message goes through the MINC-2
/// printer, which keeps its own level, and MI_log_sys_error1 writes to stderr directly), so for a MINC
/// read (`captureFd2`) file descriptor 2 itself goes to an unlinked temporary file for the duration.
/// All of it is process-wide state: it is set and restored under gItkMutex, which every ITK read here
/// holds (another thread's stderr output during a MINC read lands in that file too). Measured on Debian
/// 12 (ITK 5.2, GDCM 3.0.21, libminc 2.4.05) before this: a truncated .mha or single-file DICOM was read
/// without an error, with MetaIO's or GDCM's lines on stderr, and a garbage or truncated .mnc printed
/// three libminc lines.
class QuietLibraries
{
public:
    explicit QuietLibraries(bool captureFd2)
        : itkWarnings_(itk::Object::GetGlobalWarningDisplay()),
          gdcmWarning_(gdcm::Trace::GetWarningFlag()),
          gdcmError_(gdcm::Trace::GetErrorFlag()),
          gdcmDebug_(gdcm::Trace::GetDebugFlag()),
          gdcmWarningStream_(&gdcm::Trace::GetWarningStream()),
          gdcmErrorStream_(&gdcm::Trace::GetErrorStream()),
          gdcmDebugStream_(&gdcm::Trace::GetDebugStream()),
          cerr_(std::cerr.rdbuf(buffer_.rdbuf()))
    {
        if (captureFd2) {
            std::fflush(stderr);
            fd2File_ = std::tmpfile();
            savedFd2_ = fd2File_ ? ::dup(2) : -1;
            if (savedFd2_ >= 0) ::dup2(::fileno(fd2File_), 2);
        }
        itk::Object::SetGlobalWarningDisplay(false);
        gdcm::Trace::SetWarningStream(buffer_);
        gdcm::Trace::SetErrorStream(buffer_);
        gdcm::Trace::SetDebugStream(buffer_);
        listen();
    }
    ~QuietLibraries()
    {
        if (savedFd2_ >= 0) {
            std::fflush(stderr);
            ::dup2(savedFd2_, 2);
            ::close(savedFd2_);
        }
        if (fd2File_) std::fclose(fd2File_);
        std::cerr.rdbuf(cerr_);
        gdcm::Trace::SetDebugStream(*gdcmDebugStream_);
        gdcm::Trace::SetErrorStream(*gdcmErrorStream_);
        gdcm::Trace::SetWarningStream(*gdcmWarningStream_);
        gdcm::Trace::SetDebug(gdcmDebug_);
        gdcm::Trace::SetError(gdcmError_);
        gdcm::Trace::SetWarning(gdcmWarning_);
        itk::Object::SetGlobalWarningDisplay(itkWarnings_);
    }
    QuietLibraries(const QuietLibraries&) = delete;
    QuietLibraries& operator=(const QuietLibraries&) = delete;

    /// GDCM's warnings and errors on, into the buffer. Again after each itk::GDCMSeriesFileNames: GDCM's
    /// SerieHelper under it turns the warnings off for the process in its constructor.
    void listen()
    {
        gdcm::Trace::WarningOn();
        gdcm::Trace::ErrorOn();
        gdcm::Trace::DebugOff();
    }

    /// Everything captured so far, on one line.
    std::string text() const { return one_line(buffer_.str()); }
    /// true when GDCM said a file's pixel data are cut short (it pads them and reads on).
    bool truncated_pixels() const { return buffer_.str().find("Incomplete Pixel Data") != std::string::npos; }

private:
    std::ostringstream buffer_;
    bool itkWarnings_, gdcmWarning_, gdcmError_, gdcmDebug_;
    std::ostream *gdcmWarningStream_, *gdcmErrorStream_, *gdcmDebugStream_;
    std::streambuf* cerr_;
    std::FILE* fd2File_ = nullptr;
    int savedFd2_ = -1;
};

std::string type_name(itk::IOComponentEnum t)
{
    using C = itk::IOComponentEnum;
    switch (t) {
    case C::UCHAR: return "uint8";
    case C::CHAR: return "int8";
    case C::USHORT: return "uint16";
    case C::SHORT: return "int16";
    case C::UINT: return "uint32";
    case C::INT: return "int32";
    case C::ULONG: case C::ULONGLONG: return "uint64";
    case C::LONG: case C::LONGLONG: return "int64";
    case C::FLOAT: return "float32";
    case C::DOUBLE: return "float64";
    default: return "";
    }
}

/// The checks every ITK input shares, on the header only (before any voxel is read).
void check_header(const itk::ImageIOBase& io, const std::string& path)
{
    if (io.GetNumberOfComponents() != 1 || io.GetPixelType() != itk::IOPixelEnum::SCALAR)
        throw InputError("'" + path + "' is a " + itk::ImageIOBase::GetPixelTypeAsString(io.GetPixelType()) +
                         " image (" + std::to_string(io.GetNumberOfComponents()) +
                         " components per voxel), not a scalar volume; convert it to one scalar channel first");
    if (type_name(io.GetComponentType()).empty())
        throw InputError("'" + path + "' has voxels of type " +
                         itk::ImageIOBase::GetComponentTypeAsString(io.GetComponentType()) +
                         ", which is not a scalar number type; convert it to an integer or float type first");
    const unsigned nd = io.GetNumberOfDimensions();
    if (nd < 3 || io.GetDimensions(2) < 2) {
        std::string size;
        for (unsigned d = 0; d < std::min(nd, 3u); ++d) size += (d ? "x" : "") + std::to_string(io.GetDimensions(d));
        throw InputError("'" + path + "' holds 2D data (" + size + "), not a volume; give a 3D scan (for DICOM: "
                         "the folder holding all slices of the series)");
    }
}

/// The image ITK delivered (LPS: world = origin + direction * diag(spacing) * ijk) as a RawScan in RAS.
RawScan raw_from_image(const ImageF3& image)
{
    RawScan raw;
    raw.data = reinterpret_cast<const unsigned char*>(image.GetBufferPointer());
    raw.type = "float32";
    raw.bytes = 4;
    const auto size = image.GetLargestPossibleRegion().GetSize();
    const auto& spacing = image.GetSpacing();
    const auto& origin = image.GetOrigin();
    const auto& dir = image.GetDirection();
    // LPS -> RAS: negate the world's x and y rows.
    const double f[3] = {-1.0, -1.0, 1.0};
    for (int r = 0; r < 3; ++r) {
        raw.dims[r] = int64_t(size[r]);
        for (int c = 0; c < 3; ++c) raw.A[r][c] = f[r] * dir[r][c] * spacing[c];
        raw.t[r] = f[r] * origin[r];
    }
    return raw;
}

std::string meta_string(const itk::MetaDataDictionary& d, const std::string& key)
{
    std::string v;
    itk::ExposeMetaData<std::string>(d, key, v);
    while (!v.empty() && (v.back() == ' ' || v.back() == '\0')) v.pop_back();
    return v;
}

bool parse3(const std::string& s, double out[3])
{
    std::string t = s;
    std::replace(t.begin(), t.end(), '\\', ' ');
    std::istringstream in(t);
    return bool(in >> out[0] >> out[1] >> out[2]);
}

bool parse6(const std::string& s, double out[6])
{
    std::string t = s;
    std::replace(t.begin(), t.end(), '\\', ' ');
    std::istringstream in(t);
    for (int i = 0; i < 6; ++i)
        if (!(in >> out[i])) return false;
    return true;
}

std::string fmt(double v)
{
    std::ostringstream os;
    os.precision(6);
    os << v;
    return os.str();
}

itk::GDCMSeriesFileNames::Pointer series_names(const std::string& dir)
{
    // SetDirectory below makes GDCM parse every file of the folder, and GDCM asserts on one cut short
    // inside an element (dicom_check.h): walk them first, in name order, so the error names the first
    // broken file.
    {
        namespace fs = std::filesystem;
        std::vector<std::string> files;
        std::error_code ec;
        for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec))
            if (it->is_regular_file(ec)) files.push_back(it->path().string());
        std::sort(files.begin(), files.end());
        for (const std::string& f : files) check_dicom_file(f);
    }
    auto names = itk::GDCMSeriesFileNames::New();
    // Series details: slices of one UID that differ in size or orientation are listed apart instead of
    // being stacked into one wrong volume.
    names->SetUseSeriesDetails(true);
    names->SetRecursive(false);
    names->SetDirectory(dir);
    return names;
}

std::string describe(const DicomSeries& s)
{
    std::string out = s.uid + " (";
    if (!s.description.empty()) out += "\"" + s.description + "\", ";
    if (!s.modality.empty()) out += s.modality + ", ";
    return out + std::to_string(s.files) + " file" + (s.files == 1 ? "" : "s") + ")";
}

/// ITK's object factories, GDCM and MetaIO keep global state (and QuietLibraries changes it); readers here
/// create their IO objects directly (no factory lookup), and one ITK read or DICOM directory scan runs at
/// a time.
std::mutex gItkMutex;

std::vector<DicomSeries> list_series_locked(const std::string& dir, itk::GDCMSeriesFileNames& names)
{
    std::vector<DicomSeries> out;
    for (const std::string& uid : names.GetSeriesUIDs()) {
        DicomSeries s;
        s.uid = uid;
        const auto& files = names.GetFileNames(uid);
        s.files = files.size();
        if (!files.empty()) {
            auto io = itk::GDCMImageIO::New();
            io->SetFileName(files.front());
            try {
                io->ReadImageInformation();
                s.description = meta_string(io->GetMetaDataDictionary(), "0008|103e");
                s.modality = meta_string(io->GetMetaDataDictionary(), "0008|0060");
            } catch (const itk::ExceptionObject&) {
                // the listing still names the series; reading it reports the problem
            }
        }
        out.push_back(s);
    }
    (void)dir;
    std::sort(out.begin(), out.end(), [](const DicomSeries& a, const DicomSeries& b) { return a.uid < b.uid; });
    return out;
}

void require_dir(const std::string& dir)
{
    namespace fs = std::filesystem;
    std::error_code ec;
    if (!fs::is_directory(dir, ec))
        throw InputError("'" + dir + "' is not a readable folder; pass the folder holding the DICOM slices");
    fs::directory_iterator it(dir, ec);
    if (ec) throw InputError("cannot list '" + dir + "' (" + ec.message() + "); check its permissions");
}

} // namespace

namespace {

ScanVolume read_with(const std::string& path, const ScanReadOptions& options)
{
    std::unique_lock<std::mutex> lock(gItkMutex);
    // ITK's MINCImageIO claims files by their name (.mnc, .mnc2), and only libminc prints on fd 2 itself.
    std::string low = path;
    for (auto& c : low) c = char(std::tolower(static_cast<unsigned char>(c)));
    auto ends = [&](const char* e) {
        const size_t n = std::strlen(e);
        return low.size() > n && low.compare(low.size() - n, n, e) == 0;
    };
    const bool mincName = ends(".mnc") || ends(".mnc2");
    std::optional<QuietLibraries> quiet(std::in_place, mincName);
    // The IO classes tried, in this order; each recognises its files by content (magic, header size).
    std::vector<std::pair<std::string, itk::ImageIOBase::Pointer>> ios = {
        {"nrrd", itk::NrrdImageIO::New().GetPointer()},
        {"metaimage", itk::MetaImageIO::New().GetPointer()},
        {"minc", itk::MINCImageIO::New().GetPointer()},
        {"dicom", itk::GDCMImageIO::New().GetPointer()},
    };
    // A name that says NRRD, MetaImage or MINC is read by that format only: the content sniffing below
    // would hand a broken file of those formats to the next candidates, GDCM last, which aborts the
    // process on some truncated inputs (Debian's GDCM 3.0 keeps its asserts: nrrd fuzz target, a 133-byte
    // file with "DICM" at byte 128, "gdcmReader.cxx:385: Assertion `is.good()' failed").
    std::string named, label; // the format the name gives, and how messages call it ("" = none)
    if (ends(".nrrd") || ends(".nhdr")) named = "nrrd", label = "NRRD";
    else if (ends(".mha") || ends(".mhd")) named = "metaimage", label = "MetaImage";
    else if (mincName) named = "minc", label = "MINC";
    // GDCM asserts on a DICOM stream cut short inside an element, already in CanReadFile: walk its
    // structure first (dicom_check.h). Nothing to walk for other content.
    const bool dicomContent = named.empty() && check_dicom_file(path);
    if (!named.empty())
        ios.erase(std::remove_if(ios.begin(), ios.end(), [&](const auto& c) { return c.first != named; }), ios.end());
    std::string format;
    itk::ImageIOBase::Pointer io;
    for (auto& [name, candidate] : ios) {
        bool can = false;
        try {
            can = candidate->CanReadFile(path.c_str());
        } catch (const itk::ExceptionObject&) {
            can = false;
        }
        if (can) {
            format = name;
            io = candidate;
            break;
        }
    }
    if (!io && !named.empty())
        throw InputError("'" + printable(path) + "' is named as a " + label +
                         " file but its content does not start as one does; the file is damaged, or rename it "
                         "after its real format");
    // A file that starts as DICOM and passed the walk but that GDCM does not take: cut short between two
    // elements (the walk cannot tell where a data set should end), or no image in it.
    if (!io && dicomContent)
        throw InputError("'" + printable(path) + "' starts as a DICOM file but GDCM does not read an image from it: "
                         "it is truncated or holds no pixel data; re-export or copy the file again");
    if (!io)
        throw InputError("'" + path + "' is not a format vdb_isofit reads (NIfTI .nii/.nii.gz/.hdr, NRRD .nrrd/.nhdr, "
                         "MetaImage .mha/.mhd, MINC .mnc, DICOM, INR .inr, or OpenVDB .vdb); convert it to one of them");
    ScanInfo info;
    info.format = format;
    info.transformSource = "header";
    ImageF3::Pointer image;
    try {
        io->SetFileName(path);
        check_header_fields(path, format); // before ITK parses the header
        io->ReadImageInformation();
        check_header(*io, path);
        // ITK allocates the announced image before reading a voxel: the header must fit the file first.
        AnnouncedScan announced;
        announced.format = format;
        announced.voxels = 1;
        for (unsigned d = 0; d < io->GetNumberOfDimensions(); ++d) {
            const uint64_t n = io->GetDimensions(d);
            announced.voxels = n != 0 && announced.voxels > UINT64_MAX / n ? UINT64_MAX : announced.voxels * n;
        }
        announced.bytesPerVoxel = uint64_t(io->GetComponentSize()) * io->GetNumberOfComponents();
        // A size of 0 on any axis: no volume at all. MetaIO then still reads (compressed: a buffer of
        // CompressedDataSize or of what it computed from the data file, -1 for a folder; mha fuzz target,
        // a new[] of 2^64 - 1 bytes).
        if (announced.voxels == 0) {
            std::string dims;
            for (unsigned d = 0; d < io->GetNumberOfDimensions(); ++d)
                dims += (d ? " x " : "") + std::to_string(io->GetDimensions(d));
            throw InputError("'" + printable(path) + "' announces a volume of " + dims +
                             " voxels, which holds none; the header is corrupt, re-export the file");
        }
        check_announced_size(path, announced);
        info.dataType = type_name(io->GetComponentType());
        info.bigEndian = io->GetByteOrder() == itk::IOByteOrderEnum::BigEndian;
        if (io->GetNumberOfDimensions() > 3)
            for (unsigned d = 3; d < io->GetNumberOfDimensions(); ++d)
                if (io->GetDimensions(d) > 1) {
                    info.notes.push_back("4D or higher: only the first 3D volume was read");
                    break;
                }
        if (format == "dicom") {
            auto* g = static_cast<itk::GDCMImageIO*>(io.GetPointer());
            info.scaleSlope = g->GetRescaleSlope();
            info.scaleIntercept = g->GetRescaleIntercept();
        }
        auto reader = itk::ImageFileReader<ImageF3>::New();
        reader->SetImageIO(io);
        reader->SetFileName(path);
        reader->Update();
        image = reader->GetOutput();
    } catch (const InputError&) {
        throw;
    } catch (const itk::ExceptionObject& e) {
        throw InputError("'" + path + "' cannot be read as " + info.format + " (" + printable_excerpt(itk_reason(e)) +
                         "); the file is truncated or corrupt, re-export it");
    } catch (const std::exception& e) {
        throw InputError("'" + path + "' cannot be read as " + info.format + " (" + printable_excerpt(e.what()) +
                         "); the file is truncated or corrupt, re-export it");
    }
    // MetaIO prints only when a read failed, and ITK 5.2 then returns what was read; GDCM pads cut-short
    // pixel data and warns.
    if (format == "metaimage" && !quiet->text().empty())
        throw InputError("'" + path + "' cannot be read as metaimage (MetaIO: " + quiet->text() +
                         "); the file is truncated or corrupt, re-export it");
    if (format == "dicom" && quiet->truncated_pixels())
        throw InputError("'" + path + "' is truncated: its pixel data end early (GDCM: Incomplete Pixel Data); "
                         "re-export the file");
    quiet.reset();
    lock.unlock();
    return build_scan_grid(raw_from_image(*image), info, path, options);
}

} // namespace

ScanVolume read_itk_file(const std::string& path, const ScanReadOptions& options)
{
    return read_with(path, options);
}

std::vector<DicomSeries> list_dicom_series(const std::string& dir)
{
    require_dir(dir);
    std::lock_guard<std::mutex> lock(gItkMutex);
    QuietLibraries quiet(false);
    auto names = series_names(dir);
    return list_series_locked(dir, *names);
}

ScanVolume read_dicom_series(const std::string& dir, const ScanReadOptions& options)
{
    require_dir(dir);
    std::unique_lock<std::mutex> lock(gItkMutex);
    std::optional<QuietLibraries> quiet(std::in_place, false);
    auto names = series_names(dir);
    const std::vector<DicomSeries> all = list_series_locked(dir, *names);
    if (all.empty())
        throw InputError("'" + dir + "' holds no DICOM files; pass the folder of a DICOM series, or a scan file");
    std::string listing;
    for (const auto& s : all) listing += (listing.empty() ? "" : ", ") + describe(s);
    const DicomSeries* chosen = nullptr;
    if (!options.series.empty()) {
        for (const auto& s : all)
            if (s.uid == options.series) chosen = &s;
        if (!chosen)
            throw InputError("'" + dir + "' has no DICOM series '" + options.series + "'; its series: " + listing);
    } else if (all.size() > 1) {
        throw InputError("'" + dir + "' holds " + std::to_string(all.size()) + " DICOM series: " + listing +
                         "; pick one with --series UID");
    } else {
        chosen = &all.front();
    }
    const std::vector<std::string> files = names->GetFileNames(chosen->uid);
    quiet->listen();
    if (files.size() < 2)
        throw InputError("'" + dir + "' series " + chosen->uid + " has " + std::to_string(files.size()) +
                         " slice: 2D data, not a volume; give the folder holding all slices of the series");

    ScanInfo info;
    info.format = "dicom-series";
    info.transformSource = "slices";
    info.seriesUid = chosen->uid;
    info.slices = files.size();
    auto io = itk::GDCMImageIO::New();
    ImageF3::Pointer image;
    std::vector<std::array<double, 3>> positions;
    double iop[6] = {1, 0, 0, 0, 1, 0};
    try {
        io->SetFileName(files.front());
        io->ReadImageInformation();
        if (io->GetNumberOfComponents() != 1 || io->GetPixelType() != itk::IOPixelEnum::SCALAR)
            throw InputError("'" + dir + "' series " + chosen->uid + " is a " +
                             itk::ImageIOBase::GetPixelTypeAsString(io->GetPixelType()) +
                             " image, not a scalar volume; give a greyscale series");
        auto reader = itk::ImageSeriesReader<ImageF3>::New();
        reader->SetImageIO(io);
        reader->SetFileNames(files);
        reader->Update();
        image = reader->GetOutput();
        info.dataType = type_name(io->GetComponentType());
        info.scaleSlope = io->GetRescaleSlope();
        info.scaleIntercept = io->GetRescaleIntercept();
        const auto* dicts = reader->GetMetaDataDictionaryArray();
        for (size_t i = 0; dicts && i < dicts->size(); ++i) {
            double p[3];
            if (!parse3(meta_string(*(*dicts)[i], "0020|0032"), p))
                throw InputError("'" + files[i] + "' has no Image Position (Patient); the series cannot be stacked, "
                                 "re-export it from the scanner or PACS");
            positions.push_back({{p[0], p[1], p[2]}});
            if (i == 0 && !parse6(meta_string(*(*dicts)[i], "0020|0037"), iop))
                throw InputError("'" + files[i] + "' has no Image Orientation (Patient); re-export the series");
        }
    } catch (const InputError&) {
        throw;
    } catch (const itk::ExceptionObject& e) {
        throw InputError("'" + dir + "' series " + chosen->uid + " cannot be read (" + itk_reason(e) +
                         "); a slice is truncated or corrupt, re-export the series");
    }
    if (positions.size() != files.size())
        throw InputError("'" + dir + "' series " + chosen->uid + ": slice positions could not be read; re-export it");
    if (quiet->truncated_pixels())
        throw InputError("'" + dir + "' series " + chosen->uid + " has a truncated slice: its pixel data end early "
                         "(GDCM: Incomplete Pixel Data); copy the series again or re-export it");
    quiet.reset();
    lock.unlock();

    // ITK stacks the slices with the spacing of the first and last positions and only warns about gaps
    // (itkWarningMacro); a missing or duplicated slice would put every slice after it at the wrong place.
    // So the gaps along the slice normal are checked here.
    const double nrm[3] = {iop[1] * iop[5] - iop[2] * iop[4], iop[2] * iop[3] - iop[0] * iop[5],
                           iop[0] * iop[4] - iop[1] * iop[3]};
    std::vector<double> along(positions.size());
    for (size_t i = 0; i < positions.size(); ++i)
        along[i] = positions[i][0] * nrm[0] + positions[i][1] * nrm[1] + positions[i][2] * nrm[2];
    // The reference spacing is the smallest gap: a missing slice makes one gap twice it.
    double step = along[1] - along[0];
    for (size_t i = 2; i < along.size(); ++i)
        if (std::abs(along[i] - along[i - 1]) < std::abs(step)) step = along[i] - along[i - 1];
    if (!(std::abs(step) > 1e-6))
        throw InputError("'" + dir + "' series " + chosen->uid + " has slices at the same position (duplicates, or a "
                         "time series in one folder); keep one volume's slices in the folder");
    for (size_t i = 1; i < along.size(); ++i) {
        const double gap = along[i] - along[i - 1];
        if (std::abs(gap - step) > 0.01 * std::abs(step)) {
            const std::string where = "between " + fmt(along[i - 1]) + " and " + fmt(along[i]) + " mm along the normal";
            if (gap / step > 1.5)
                throw InputError("'" + dir + "' series " + chosen->uid + " is missing a slice " + where + " (gap " +
                                 fmt(std::abs(gap)) + " mm, spacing " + fmt(std::abs(step)) +
                                 " mm); copy the whole series into the folder");
            throw InputError("'" + dir + "' series " + chosen->uid + " has unevenly spaced slices " + where + " (gap " +
                             fmt(std::abs(gap)) + " mm, mean " + fmt(std::abs(step)) +
                             " mm); resample it to even spacing first");
        }
    }
    RawScan raw = raw_from_image(*image);
    // The stacking axis from the positions themselves (first to last slice, per slice, LPS -> RAS), so a
    // series stacked against its normal or with a gantry tilt (sheared) is placed as the slices say.
    const double f[3] = {-1.0, -1.0, 1.0};
    for (int r = 0; r < 3; ++r) {
        raw.A[r][2] = f[r] * (positions.back()[r] - positions.front()[r]) / double(positions.size() - 1);
        raw.t[r] = f[r] * positions.front()[r];
    }
    return build_scan_grid(raw, info, dir, options);
}

} // namespace vdb_isofit
